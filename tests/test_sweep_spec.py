"""Sweep specs: axes -> cells, shared fits, and errors naming the file, line and field."""

from __future__ import annotations

import textwrap

import pytest

from jaxlrl.errors import JaxlrlError
from jaxlrl.sweep import boundary, load_sweep_spec, parse_sweep_text

TASKS = """\
seeds = 2
[[task]]
name = "a"
target = { min = [-6, 8, 12], max = [6, 18, 26] }
[[task]]
name = "b"
target = { min = [-6, 4, 10], max = [8, 14, 24] }
"""


def _spec(tmp_path, text: str, name: str = "s.toml"):
    (tmp_path / "tasks.toml").write_text(TASKS)
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


def test_product_of_axes_and_shared_fits(tmp_path):
    spec = load_sweep_spec(
        _spec(
            tmp_path,
            """
            [[data]]
            name = "s0"
            variations = 2
            [[data]]
            name = "s1"
            seed = 1
            variations = 2
            [[model]]
            name = "gpdm"
            iters = 5
            [[tasks]]
            name = "two"
            file = "tasks.toml"
            [[learner]]
            name = "a5"
            alpha = 0.5
            [[learner]]
            name = "a3"
            alpha = 0.3
            [[grid]]
            name = "g"
            shape = [12, 10]
            max_move_step = "none"
            move_limit_rule = "fixed"
            """,
        )
    )
    assert len(spec.cells) == 4  # 2 data x 2 learners, the last axis fastest
    assert [c.axes["data"] for c in spec.cells] == ["s0", "s0", "s1", "s1"]
    assert [c.axes["learner"] for c in spec.cells] == ["a5", "a3", "a5", "a3"]
    assert len(spec.fits) == 2  # one per data source: the learners share it
    assert spec.cells[0].fit.key == spec.cells[1].fit.key != spec.cells[2].fit.key
    assert spec.cells[0].learner == {"alpha": 0.5}
    assert spec.cells[0].grid == {
        "shape": [12, 10],
        "max_move_step": None,
        "move_limit_rule": "fixed",
    }
    assert spec.cells[0].tasks["file"] == str((tmp_path / "tasks.toml").resolve())
    assert len({c.id for c in spec.cells}) == 4
    # the same settings parse to the same cells and fit keys (what --resume compares)
    again = load_sweep_spec(tmp_path / "s.toml")
    assert again.to_dict() == spec.to_dict()


def test_fit_key_follows_content_not_names(tmp_path):
    a = parse_sweep_text(
        '[[data]]\nname = "x"\nvariations = 2\n[[model]]\nname = "m"\niters = 5\n',
        file=str(tmp_path / "a.toml"),
    )
    b = parse_sweep_text(
        '[[data]]\nname = "y"\nvariations = 2\n[[model]]\nname = "n"\niters = 5\n',
        file=str(tmp_path / "b.toml"),
    )
    c = parse_sweep_text(
        '[[data]]\nname = "x"\nvariations = 2\n[[model]]\nname = "m"\niters = 6\n',
        file=str(tmp_path / "c.toml"),
    )
    assert a.cells[0].fit.key == b.cells[0].fit.key != c.cells[0].fit.key


def test_explicit_cells(tmp_path):
    spec = load_sweep_spec(
        _spec(
            tmp_path,
            """
            combine = "list"
            [[tasks]]
            name = "one"
            file = "tasks.toml"
            [[tasks]]
            name = "split"
            file = "tasks.toml"
            slices = 2
            [[cell]]
            tasks = "one"
            [[cell]]
            tasks = "split"
            """,
        )
    )
    assert [c.axes["tasks"] for c in spec.cells] == ["one", "split"]
    assert [c.slices for c in spec.cells] == [1, 2]
    assert spec.cells[0].fit.key == spec.cells[1].fit.key


@pytest.mark.parametrize(
    ("text", "line", "field", "words"),
    [
        ('[[data]]\nname = "d"\nsource = "mocap"\n', 1, "data[0].source", "embedded"),
        ('[[data]]\nname = "d"\nvariations = 0\n', 1, "data[0].variations", ">= 1"),
        ('[[tasks]]\nname = "t"\nfile = "missing.toml"\n', 1, "tasks[0].file", "not found"),
        ('[[grid]]\nname = "g"\nshape = [1, 5]\n', 1, "grid[0].shape", "[nx, ny]"),
        ('[[grid]]\nname = "g"\nmax_move_step = -1\n', 1, "grid[0].max_move_step", "none"),
        (
            '[[grid]]\nname = "g"\nmove_limit_rule = "auto"\n',
            1,
            "grid[0].move_limit_rule",
            "'connected' or 'fixed'",
        ),
        ('combine = "zip"\n', 1, "combine", "product"),
        ('name = "x"\n\ncpus_per_cell = 0\n', 3, "cpus_per_cell", ">= 1"),
        ('[[cell]]\ndata = "x"\n', 1, "cell", "list"),
        ('combine = "list"\n[[cell]]\ndata = "nope"\n', 2, "cell[0].data", "no data entry"),
        ('[[learner]]\nname = "x"\n[[learner]]\nname = "x"\n', 3, "learner[1].name", "duplicate"),
        ("[[data]]\nname = [\n", None, None, "invalid TOML"),
    ],
)
def test_errors_name_file_line_and_field(tmp_path, text, line, field, words):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(JaxlrlError) as info:
        load_sweep_spec(path)
    err = info.value
    assert err.file == str(path)
    if line is not None:
        assert err.line == line
    if field is not None:
        assert err.field == field
    if words is not None:
        assert words in err.message


def test_unknown_fit_field_is_named_with_its_line(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text('[[model]]\nname = "a"\n\n[[model]]\nname = "b"\nbogus = 1\n')
    spec = load_sweep_spec(path)
    with pytest.raises(JaxlrlError) as info:
        boundary.check_spec(spec)
    assert info.value.file == str(path) and info.value.line == 4
    assert info.value.field.startswith("model[1]") and "bogus" in info.value.message


def test_unknown_learner_field_is_named(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text('[[learner]]\nname = "ok"\n[[learner]]\nname = "x"\nalhpa = 0.3\n')
    with pytest.raises(JaxlrlError) as info:
        boundary.check_spec(load_sweep_spec(path))
    assert info.value.line == 3 and "alhpa" in info.value.message


def test_bad_task_file_is_named(tmp_path):
    (tmp_path / "t.toml").write_text('[[task]]\nname = "a"\n')
    path = tmp_path / "s.toml"
    path.write_text('[[tasks]]\nname = "t"\nfile = "t.toml"\n')
    with pytest.raises(JaxlrlError) as info:
        boundary.check_spec(load_sweep_spec(path))
    assert info.value.file == str(path) and info.value.line == 1
    assert "target" in str(info.value) and "t.toml" in str(info.value)


def test_cmu_files_found_in_the_cmu_dir(tmp_path, cmu_path, monkeypatch):
    monkeypatch.setenv("JAXLRL_CMU_DIR", str(cmu_path))
    path = tmp_path / "s.toml"
    path.write_text('[[data]]\nname = "c"\nsource = "cmu"\nasf = "13.asf"\namc = ["13_17.amc"]\n')
    cell = load_sweep_spec(path).cells[0]
    assert cell.fit.data["asf"] == str((cmu_path / "13.asf").resolve())
    path.write_text('[[data]]\nname = "c"\nsource = "cmu"\nasf = "13.asf"\namc = ["99.amc"]\n')
    with pytest.raises(JaxlrlError, match="file not found") as info:
        load_sweep_spec(path)
    assert info.value.field == "data[0].amc[0]"


def test_sampled_targets_are_deterministic(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text(
        '[[tasks]]\nname = "r"\n'
        "sample = { n = 5, seed = 3, min = [-8, 8, 10], max = [8, 20, 26], size = [4, 3, 5] }\n"
    )
    cell = load_sweep_spec(path).cells[0]
    a, b = boundary.cell_task_file(cell), boundary.cell_task_file(cell)
    assert len(a.tasks) == 5 and a.to_dict() == b.to_dict()
    assert boundary.cell_task_count(cell) == 5
    path.write_text(path.read_text().replace('name = "r"\n', 'name = "r"\npaper = true\n'))
    with_paper = load_sweep_spec(path).cells[0]
    c = boundary.cell_task_file(with_paper)
    assert [t.name for t in c.tasks][:4] == ["a", "b", "c", "d"]
    assert len(c.tasks) == boundary.cell_task_count(with_paper) == 9
    assert c.tasks[4:] == a.tasks
    for t in a.tasks:
        size = [h - l for l, h in zip(t.target.lo, t.target.hi)]
        assert size == pytest.approx([4, 3, 5])
        centre = [(l + h) / 2 for l, h in zip(t.target.lo, t.target.hi)]
        assert all(lo <= c <= hi for c, lo, hi in zip(centre, [-8, 8, 10], [8, 20, 26]))


def test_slices_cover_the_tasks_in_order():
    for n in (1, 2, 5, 7):
        for k in (1, 2, 3):
            parts = boundary.slice_bounds(n, k)
            assert [i for s in parts for i in range(n)[s]] == list(range(n))
            assert all(s.stop > s.start for s in parts)


def test_without_ray_the_error_says_how_to_install_it(monkeypatch):
    import sys

    from jaxlrl.sweep import driver

    monkeypatch.setitem(sys.modules, "ray", None)  # ``import ray`` raises ImportError
    with pytest.raises(JaxlrlError, match=r"pip install 'jaxlrl\[cluster\]'"):
        driver.import_ray()


def test_worker_env_matches_the_cpus_requested():
    from jaxlrl.sweep import worker_env

    env = worker_env(3)
    assert env["OMP_NUM_THREADS"] == env["OPENBLAS_NUM_THREADS"] == env["JAXLRL_CPUS"] == "3"
    assert "--xla_force_host_platform_device_count=3" in env["XLA_FLAGS"]


def test_jaxlrl_cpus_caps_the_cores(monkeypatch):
    from jaxlrl import runtime

    monkeypatch.delenv("JAXLRL_CPUS", raising=False)
    n = runtime.cpu_cores()
    monkeypatch.setenv("JAXLRL_CPUS", "1")
    assert runtime.cpu_cores() == 1
    monkeypatch.setenv("JAXLRL_CPUS", str(n + 5))
    assert runtime.cpu_cores() == n


def test_data_sources_are_the_libraries_sources(tmp_path):
    """Embedded (seed, scale, speed), ASF/AMC and BVH tables read as the
    :class:`~jaxlrl.motion.DataSource` a task file's ``[data]`` would give; files by their
    content in the fit key."""
    from jaxlrl import motion

    for f in ("a.bvh", "b.bvh", "s.asf", "t.amc"):
        (tmp_path / f).write_text("x\n")
    spec = load_sweep_spec(
        _spec(
            tmp_path,
            """
            [[data]]
            name = "fast"
            seed = 2
            speed = 2
            scale = 0.85
            [[data]]
            name = "rig"
            source = "bvh"
            bvh = ["a.bvh", "b.bvh"]
            units = "cm"
            fps = 60
            mirror = false
            [[data]]
            name = "takes"
            source = "asf_amc"
            asf = "s.asf"
            amc = "t.amc"
            amc_fps = 60
            """,
        )
    )
    got = [boundary.data_source(d) for d in spec.axes["data"]]
    assert got[0] == motion.DataSource(seed=2, speed=2.0, scale=0.85)
    bvh = tuple(str((tmp_path / f).resolve()) for f in ("a.bvh", "b.bvh"))
    assert got[1] == motion.DataSource(kind="bvh", bvh=bvh, units="cm", fps=60.0, mirror=False)
    assert got[2] == motion.DataSource(
        kind="asf_amc",
        asf=str((tmp_path / "s.asf").resolve()),
        amc=(str((tmp_path / "t.amc").resolve()),),
        amc_fps=60.0,
    )
    boundary.check_spec(spec)
    # an embedded table without the new keys keeps its fit key (no scale / speed stated)
    plain = parse_sweep_text('[[data]]\nname = "x"\n', file=str(tmp_path / "p.toml"))
    assert plain.axes["data"][0] == {
        "name": "x",
        "source": "embedded",
        "seed": 0,
        "variations": 10,
        "frames": 40,
    }
    key = plain.cells[0].fit.key
    (tmp_path / "a.bvh").write_text("changed\n")
    again = load_sweep_spec(tmp_path / "s.toml")
    assert again.cells[1].fit.key != spec.cells[1].fit.key  # a file's content changed
    assert parse_sweep_text('[[data]]\nname = "y"\n', file="q.toml").cells[0].fit.key == key


@pytest.mark.parametrize(
    ("table", "field", "message"),
    [
        ('source = "bvh"', "data[0].bvh", "needs 'bvh'"),
        ('source = "bvh"\nbvh = []', "data[0].bvh", "at least one"),
        ('source = "bvh"\nbvh = ["missing.bvh"]', "data[0].bvh[0]", "file not found"),
        ("speed = -1", "data[0].speed", "number > 0"),
        ('source = "bvh"\nbvh = ["a.bvh"]\nmirror = "yes"', "data[0].mirror", "true or false"),
        ('source = "bvh"\nbvh = ["a.bvh"]\nunits = 3', "data[0].units", "a name"),
        ('source = "asf_amc"\nasf = "s.asf"\nunits = "cm"', "data[0]", "unknown key"),
        ('source = "fbx"', "data[0].source", "'bvh'"),
    ],
)
def test_data_table_errors_name_file_line_field(tmp_path, table, field, message):
    (tmp_path / "a.bvh").write_text("x\n")
    (tmp_path / "s.asf").write_text("x\n")
    path = _spec(tmp_path, f'name = "e"\n\n[[data]]\nname = "d"\n{table}\n')
    with pytest.raises(JaxlrlError, match=message) as info:
        load_sweep_spec(path)
    assert info.value.field == field and info.value.line == 3
    assert str(info.value).startswith(f"{path}:3")


def test_a_bad_rig_value_is_named_before_any_cell_runs(tmp_path):
    (tmp_path / "a.bvh").write_text("x\n")
    path = _spec(tmp_path, '[[data]]\nname = "d"\nsource = "bvh"\nbvh = ["a.bvh"]\nup = "w"\n')
    spec = load_sweep_spec(path)  # a name: its value is the DataSource's to check
    with pytest.raises(JaxlrlError, match="expected one of") as info:
        boundary.check_spec(spec)
    assert info.value.field == "data[0].up" and info.value.line == 1


def test_reachable_samples_parse_with_the_papers_defaults(tmp_path):
    """A ``sample`` without min / max: boxes drawn on the cell's fit (count known before),
    the paper's size and every second one with an obstacle unless stated; with
    ``paper = true`` the paper's four boxes come first."""
    spec = load_sweep_spec(
        _spec(
            tmp_path,
            """
            [[tasks]]
            name = "g"
            paper = true
            sample = { n = 6, seed = 3 }
            [[tasks]]
            name = "h"
            sample = { n = 2, size = [2, 2, 2], obstacles = 0 }
            """,
        )
    )
    g, h = spec.cells
    assert g.tasks["sample"] == {
        "reachable": True,
        "n": 6,
        "seed": 3,
        "size": [4.0, 3.0, 5.0],
        "obstacles": 0.5,
    }
    assert g.tasks["paper"] is True and boundary.cell_task_count(g) == 10
    assert h.tasks["sample"]["obstacles"] == 0.0 and boundary.cell_task_count(h) == 2
    boundary.check_spec(spec)
    with pytest.raises(JaxlrlError, match="drawn on a fit"):
        boundary.cell_task_file(g)  # no fit given


@pytest.mark.parametrize(
    ("sample", "field", "message"),
    [
        ("{ seed = 1 }", "tasks[0].sample.n", "missing 'n'"),
        ("{ n = 2, obstacles = 1.5 }", "tasks[0].sample.obstacles", r"in \[0, 1\]"),
        ("{ n = 2, size = [1, 0, 1] }", "tasks[0].sample.size", "sizes > 0"),
        (
            "{ n = 2, min = [0, 0, 0], max = [1, 1, 1], size = [1, 1, 1], obstacles = 0.5 }",
            "tasks[0].sample",
            "unknown key",
        ),
    ],
)
def test_sample_errors_name_file_line_field(tmp_path, sample, field, message):
    path = _spec(tmp_path, f'[[tasks]]\nname = "t"\nsample = {sample}\n')
    with pytest.raises(JaxlrlError, match=message) as info:
        load_sweep_spec(path)
    assert info.value.field == field and info.value.line == 1
