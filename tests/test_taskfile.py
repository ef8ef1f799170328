"""Task-file parsing: valid TOML/JSON, and every bad field named with its file."""

from __future__ import annotations

import json

import pytest

from jaxlrl.errors import JaxlrlError
from jaxlrl.pipeline import load_task_file
from jaxlrl.pipeline.taskfile import parse_task_dict
from jaxlrl.rl import Box, Task

GOOD_TOML = """
seeds = 4
start = "guard"
offset = [1.0, 0.0, -2.0]

[learner]
episodes = 50

[[task]]
name = "a"
target = { min = [-2, 12, 18], max = [2, 15, 23] }
obstacles = [ { min = [-2, 12, 18], max = [0, 15, 23] } ]

[[task]]
name = "b"
target = { min = [-2, 12, 18], max = [0, 15, 23] }
start = 17
"""


def test_toml_and_json_agree(tmp_path):
    p = tmp_path / "t.toml"
    p.write_text(GOOD_TOML)
    tf = load_task_file(p)
    assert [t.name for t in tf.tasks] == ["a", "b"]
    assert tf.seeds == 4 and tf.learner == {"episodes": 50}
    # the stated offset is applied to every box
    assert all(isinstance(t, Task) for t in tf.tasks)
    assert tf.tasks[0].target == Box((-1.0, 12.0, 16.0), (3.0, 15.0, 21.0))
    assert tf.tasks[0].obstacles[0] == Box((-1.0, 12.0, 16.0), (1.0, 15.0, 21.0))
    assert tf.starts == ("guard", 17)
    assert tf.tasks[1].start == 17 and tf.tasks[0].start is None
    # files keep min/max corners
    assert tf.to_dict()["task"][0]["target"] == {
        "min": [-1.0, 12.0, 16.0],
        "max": [3.0, 15.0, 21.0],
    }
    j = tmp_path / "t.json"
    raw = tf.to_dict()
    raw["offset"] = [0.0, 0.0, 0.0]  # boxes are already shifted
    j.write_text(json.dumps(raw))
    tf2 = load_task_file(j)
    assert tf2.tasks == tf.tasks and tf2.starts == tf.starts


def test_frame_and_units_default_to_the_paper_reading_and_round_trip(tmp_path):
    box = {"min": [0, 0, 0], "max": [1, 1, 1]}
    tf = parse_task_dict({"task": [{"name": "a", "target": box}]})
    assert tf.reading.to_dict() == {"frame": "root", "units": "inch"}
    other = parse_task_dict(
        {"frame": "ground", "units": "cm", "task": [{"name": "a", "target": box}]}
    )
    assert (other.reading.frame, other.reading.units) == ("ground", "cm")
    j = tmp_path / "t.json"
    j.write_text(json.dumps({**other.to_dict(), "offset": [0.0, 0.0, 0.0]}))
    assert load_task_file(j).reading == other.reading


def test_latent_point_start_is_kept_beside_the_task():
    tf = parse_task_dict(
        {
            "start": [0.5, -1.0],
            "task": [{"name": "a", "target": {"min": [0, 0, 0], "max": [1, 1, 1]}}],
        }
    )
    assert tf.starts == ((0.5, -1.0),) and tf.tasks[0].start is None
    assert tf.to_dict()["task"][0]["start"] == [0.5, -1.0]


@pytest.mark.parametrize(
    "mutate, field, text",
    [
        (lambda d: d["task"][0]["target"].update(min=[3, 12, 18]), "task[0].target", "greater"),
        (lambda d: d["task"][0]["target"].update(min=[0, 12]), "task[0].target.min", "3 numbers"),
        (
            lambda d: d["task"][0]["target"].update(max=[0, "x", 1]),
            "task[0].target.max[1]",
            "number",
        ),
        (
            lambda d: d["task"][0]["target"].update(max=[0, float("nan"), 1]),
            "task[0].target.max[1]",
            "finite",
        ),
        (lambda d: d["task"][0].pop("target"), "task[0].target", "missing"),
        (lambda d: d["task"][0].update(effector="nose"), "task[0].effector", "left_fist"),
        (lambda d: d["task"][0].update(start=-1), "task[0].start", ">= 0"),
        (lambda d: d["task"][0].update(start="home"), "task[0].start", "guard"),
        (lambda d: d["task"][0].update(colour=1), "task[0]", "unknown"),
        (lambda d: d["task"][1].update(name="a"), "task[1].name", "duplicate"),
        (lambda d: d.update(seeds=0), "seeds", "positive"),
        (lambda d: d.update(task=[]), "task", "non-empty"),
        (lambda d: d.update(offset=[1, 2]), "offset", "3 numbers"),
        (lambda d: d["task"][0].update(obstacles={"min": [0, 0, 0]}), "task[0].obstacles", "list"),
        (lambda d: d.update(learner=3), "learner", "table"),
        (lambda d: d.update(frame="pelvis"), "frame", "root"),
        (lambda d: d.update(units="feet"), "units", "inch"),
        (lambda d: d.update(units=["inch"]), "units", "inch"),
    ],
)
def test_bad_fields_are_named(tmp_path, mutate, field, text):
    import tomllib

    data = tomllib.loads(GOOD_TOML)
    mutate(data)
    with pytest.raises(JaxlrlError, match=text) as err:
        parse_task_dict(data, file="tasks.toml")
    assert err.value.field == field
    assert "tasks.toml" in str(err.value)


def test_bad_files(tmp_path):
    with pytest.raises(JaxlrlError, match="not found"):
        load_task_file(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("seeds = 3\n[[task]\nname = 'x'\n")
    with pytest.raises(JaxlrlError) as err:
        load_task_file(bad)
    assert err.value.line == 2 and "bad.toml" in str(err.value)
    js = tmp_path / "bad.json"
    js.write_text('{"task": [\n{"name": "a",}\n]}')
    with pytest.raises(JaxlrlError) as err:
        load_task_file(js)
    assert err.value.line == 2
    nb = tmp_path / "nb.toml"
    nb.write_bytes(b"seeds = 3\n\xff\xfe\n")
    with pytest.raises(JaxlrlError, match="UTF-8"):
        load_task_file(nb)
    yml = tmp_path / "t.yaml"
    yml.write_text("a: 1")
    with pytest.raises(JaxlrlError, match="suffix"):
        load_task_file(yml)


def test_committed_paper_task_file_is_the_papers_tasks():
    from pathlib import Path

    from jaxlrl import pipeline as P

    path = Path(__file__).resolve().parents[1] / "experiments" / "tasks" / "paper.toml"
    tf = P.load_task_file(path)
    ref = P.paper_task_file(seeds=32)
    assert tf.tasks == ref.tasks and tf.reading == ref.reading and tf.offset == (0.0, 0.0, 0.0)
    assert tf.seeds == 32


DATA_TASK = '[[task]]\nname = "a"\ntarget = { min = [0, 0, 0], max = [1, 1, 1] }\n'


def test_a_data_table_becomes_a_data_source(tmp_path):
    from jaxlrl.motion import DataSource

    f = tmp_path / "t.toml"
    f.write_text(
        '[data]\nkind = "bvh"\nbvh = ["takes/a.bvh"]\nunits = "cm"\nup = "+y"\n' + DATA_TASK
    )
    tf = load_task_file(f)
    want = DataSource(kind="bvh", bvh=(str(tmp_path / "takes/a.bvh"),), units="cm", up="+y")
    assert tf.data == want  # relative file names are read from the task file's folder
    again = parse_task_dict({**tf.to_dict(), "offset": [0.0, 0.0, 0.0]})
    assert again.data == want  # what config.json stores parses back to the same source
    f.write_text('[data]\nkind = "embedded"\nvariations = 3\n' + DATA_TASK)
    assert load_task_file(f).data == DataSource(kind="embedded", variations=3)
    # no [data]: no "data" key (the config field hashes of runs without one are unchanged)
    f.write_text(DATA_TASK)
    tf = load_task_file(f)
    assert tf.data is None and "data" not in tf.to_dict()


@pytest.mark.parametrize(
    ("table", "field", "needle"),
    [
        ('kind = "fbx"', "data.kind", "embedded, asf_amc, bvh"),
        ('kind = "bvh"\nbvh = ["a.bvh"]\nunits = "furlong"', "data.units", "cm"),
        ('kind = "bvh"\nbvh = ["a.bvh"]\nfacing = "north"', "data.facing", r"\+x, -x"),
        ('kind = "bvh"', "data.bvh", "at least one BVH file"),
        ('kind = "embedded"\nunits = "cm"', "data.kind", "need a BVH source"),
        ('kind = "bvh"\nbvh = [1, 2]', "data.bvh", "list of file names"),
        ('kind = "embedded"\nvariations = 0', "data.variations", "positive integer"),
        ('kind = "embedded"\nrig = "x"', "data", "unknown data setting"),
    ],
)
def test_bad_data_tables_name_the_file_and_field(tmp_path, table, field, needle):
    f = tmp_path / "t.toml"
    f.write_text(f"[data]\n{table}\n" + DATA_TASK)
    with pytest.raises(JaxlrlError, match=needle) as err:
        load_task_file(f)
    assert err.value.file == str(f) and err.value.field == field
    assert str(err.value).startswith(f"{f} [{field}]: ")


def test_data_that_is_not_a_table_is_refused(tmp_path):
    f = tmp_path / "t.json"
    f.write_text(
        '{"data": "bvh", "task": [{"name": "a", "target": {"min": [0,0,0], "max": [1,1,1]}}]}'
    )
    with pytest.raises(JaxlrlError, match="table of data settings") as err:
        load_task_file(f)
    assert (err.value.file, err.value.field) == (str(f), "data")


def test_plan_config_states_the_precedence_once():
    from jaxlrl.motion import DataSource
    from jaxlrl.pipeline.config import DEFAULT_SEEDS, PlanConfig, plan_config, run_settings

    src = DataSource(kind="embedded", variations=2)
    box = {"min": [0, 0, 0], "max": [1, 1, 1]}
    tf = parse_task_dict(
        {"seeds": 5, "data": src.to_dict(), "learner": {"alpha": 0.25}, "task": [{"target": box}]}
    )
    cfg, tf2 = plan_config(tf)  # nothing stated: the task file's seeds and data
    assert (cfg.seeds, cfg.data, tf2.seeds) == (5, src, 5)
    cfg, tf2 = plan_config(tf, seeds=7, data="synthetic")  # stated: over the task file
    assert (cfg.seeds, cfg.data, tf2.seeds) == (7, "synthetic", 7)
    assert run_settings(cfg, tf2).seeds == 7
    bare = parse_task_dict({"task": [{"target": box}]})
    cfg, tf2 = plan_config(bare, seeds=None)  # None: not stated; the config's default
    assert (cfg.seeds, tf2.seeds) == (DEFAULT_SEEDS, None) and cfg == PlanConfig()
    # the task file's [learner] table applies over the config's learner settings
    cfg, tf2 = plan_config(tf, learner={"alpha": 0.4, "episodes": 9})
    s = run_settings(cfg, tf2)
    assert (s.learner.alpha, s.learner.episodes, s.learner.budget) == (0.25, 9, "fixed")
    with pytest.raises(JaxlrlError, match="unknown config option") as err:
        plan_config(bare, seed=3)
    assert err.value.field == "seed"
