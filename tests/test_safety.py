"""Only our own folders deleted or written, special files and sizes, motion values in range,
edited run files named (issue 24): the run-folder and input layers directly, no fitting."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from jaxlrl.errors import JaxlrlError
from jaxlrl.motion import load_amc, load_asf, load_bvh
from jaxlrl.pipeline import PlanConfig, RunDir, demo_task_file
from jaxlrl.pipeline.rundir import (
    LOCK_FILE,
    MARKER_FILE,
    check_out_path,
    discard_refused,
)
from jaxlrl.textio import read_text

REPO = Path(__file__).resolve().parents[1]


# ---- only our own folders are emptied


def test_overwrite_of_the_empty_path_or_the_working_folder_keeps_a_canary(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "canary.txt").write_text("alive")
    with pytest.raises(JaxlrlError, match="empty") as err:
        RunDir.create("", default_name="t", overwrite=True)
    assert err.value.field == "--out"
    for out in (".", str(tmp_path), str(tmp_path.parent), "/"):
        with pytest.raises(JaxlrlError):
            RunDir.create(out, default_name="t", overwrite=True)
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    (tmp_path / "home").mkdir()
    (tmp_path / "home" / "notes").write_text("mine")
    with pytest.raises(JaxlrlError, match="home folder"):
        RunDir.create(tmp_path / "home", default_name="t", overwrite=True)
    assert (tmp_path / "canary.txt").read_text() == "alive"
    assert (tmp_path / "home" / "notes").read_text() == "mine"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["canary.txt", "home"]


def test_overwrite_empties_only_a_run_folder_or_an_empty_one(tmp_path):
    precious = tmp_path / "precious"
    precious.mkdir()
    (precious / "thesis.tex").write_text("years of work")
    with pytest.raises(JaxlrlError, match="only a jaxlrl run folder"):
        RunDir.create(precious, default_name="t", overwrite=True)
    assert sorted(p.name for p in precious.iterdir()) == ["thesis.tex"]  # not even a lock
    empty = tmp_path / "empty"
    empty.mkdir()
    assert RunDir.create(empty, default_name="t", overwrite=True).path == empty.resolve()
    assert (empty / MARKER_FILE).is_file()
    (empty / "old.txt").write_text("a run's file")
    RunDir.create(empty, default_name="t", overwrite=True)  # ours (marker): emptied
    assert {p.name for p in empty.iterdir()} == {LOCK_FILE, MARKER_FILE}


def test_out_name_too_long_is_refused_before_anything(tmp_path):
    with pytest.raises(JaxlrlError, match="too long"):
        check_out_path(tmp_path / ("x" * 300))
    assert list(tmp_path.iterdir()) == []


def test_a_refused_fresh_run_leaves_nothing(tmp_path):
    out = tmp_path / "run"
    run = RunDir.create(out, default_name="t")
    run.write_config(PlanConfig(seeds=2, grid_shape=(10, 8)), demo_task_file(seeds=2))
    assert out.resolve() in discard_refused()
    assert not out.exists()
    kept = RunDir.create(tmp_path / "kept", default_name="t")
    (kept.path / "fit_state").mkdir()  # real work: kept for --resume
    assert kept.path not in discard_refused() and (kept.path / "fit_state").is_dir()


# ---- every write checked: links never followed, a replaced folder detected


def test_symlinked_exports_or_policy_are_not_followed_on_resume(tmp_path):
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    writes = {
        "exports": lambda run: run.exports_dir,
        "policy": lambda run: run.policy_dir,
        "figures/fig5.png": lambda run: run.write_text("figures/fig5.png", "x"),
    }
    for name, write in writes.items():
        out = tmp_path / f"run_{name.split('/')[0]}"
        run = RunDir.create(out, default_name="t")
        run.write_config(PlanConfig(seeds=2, grid_shape=(10, 8)), demo_task_file(seeds=2))
        (out / name).parent.mkdir(parents=True, exist_ok=True)
        (out / name).symlink_to(elsewhere)
        with pytest.raises(JaxlrlError, match="symbolic link") as err:
            RunDir.create(out, default_name="t", resume=True)
        assert name.split("/")[-1] in str(err.value)
        with pytest.raises(JaxlrlError, match="symbolic link"):
            write(run)
    assert list(elsewhere.iterdir()) == []


def test_a_run_folder_deleted_or_replaced_mid_run_is_detected(tmp_path):
    out = tmp_path / "run"
    run = RunDir.create(out, default_name="t")
    cfg, tf = PlanConfig(seeds=2, grid_shape=(10, 8)), demo_task_file(seeds=2)
    run.write_config(cfg, tf)
    for f in out.iterdir():
        f.unlink()
    out.rmdir()
    out.mkdir()  # re-made by someone else: not this run's folder
    for write in (
        lambda: run.write_json("fit.json", {"a": 1}),
        lambda: run.policy_dir,
        lambda: run.write_summary({"tasks": []}),
    ):
        with pytest.raises(JaxlrlError, match="deleted or replaced"):
            write()
    assert list(out.iterdir()) == []


# ---- config.json, summary.json: edits named, non-finite results refused


def test_an_edited_config_json_is_refused_naming_the_field(tmp_path):
    run = RunDir.create(tmp_path / "run", default_name="t")
    run.write_config(PlanConfig(seeds=2, grid_shape=(10, 8)), demo_task_file(seeds=2))
    saved = json.loads(run.config_path.read_text())
    for field, value in (("grid_shape", [8, 10]), ("seeds", 3)):
        edited = json.loads(json.dumps(saved))
        edited["config"][field] = value
        run.config_path.write_text(json.dumps(edited, indent=2))
        with pytest.raises(JaxlrlError, match=f"config.{field}") as err:
            RunDir.open(run.path).read_config()
        assert "changed after the run wrote it" in str(err.value)
    edited = json.loads(json.dumps(saved))
    edited["config"]["reward"]["target_reward"] = 1.0 + edited["config"]["reward"]["target_reward"]
    run.config_path.write_text(json.dumps(edited))
    with pytest.raises(JaxlrlError, match="config.reward.target_reward"):
        RunDir.open(run.path).read_config()
    run.config_path.write_text(json.dumps(saved, indent=2))  # put back: accepted again
    RunDir.open(run.path).read_config()


@pytest.mark.parametrize("content", [b"\x00\xff garbage", b"[1, 2]", b'"a string"', b"{"])
def test_a_garbage_summary_is_one_clean_error(tmp_path, content):
    run = RunDir.create(tmp_path / "run", default_name="t")
    run.write_summary({"tasks": []})
    run.summary_path.write_bytes(content)
    with pytest.raises(JaxlrlError):
        run.read_summary()


def test_an_edited_summary_is_named(tmp_path):
    run = RunDir.create(tmp_path / "run", default_name="t")
    run.write_summary({"tasks": [], "wall_s": 1.0})
    run.summary_path.write_text(json.dumps({"tasks": [], "wall_s": 2.0}))
    with pytest.raises(JaxlrlError, match="summary.json was changed"):
        run.read_summary()


def test_a_non_finite_result_is_never_written_as_a_success(tmp_path):
    run = RunDir.create(tmp_path / "run", default_name="t")
    with pytest.raises(JaxlrlError, match=r"rmse = nan"):
        run.write_json("fit.json", {"objective": 1.0, "rmse": float("nan")})
    with pytest.raises(JaxlrlError, match=r"tasks.0.return = inf"):
        run.write_summary({"tasks": [{"return": float("inf")}]})
    assert not (run.path / "fit.json").exists() and not run.summary_path.exists()


# ---- special files and sizes


def test_a_fifo_task_file_is_refused_before_it_is_opened(tmp_path):
    """Refused without opening (an open would block: nothing writes to the FIFO); run in a
    child whose timeout is the hang guard."""
    fifo = tmp_path / "tasks.toml"
    os.mkfifo(fifo)
    code = (
        "import sys\nfrom jaxlrl.textio import read_text\nfrom jaxlrl.errors import JaxlrlError\n"
        "try:\n    read_text(sys.argv[1], 'task file')\nexcept JaxlrlError as e:\n"
        "    print(e)\n    sys.exit(2)\n"
    )
    res = subprocess.run(
        [sys.executable, "-c", code, str(fifo)],
        capture_output=True,
        text=True,
        timeout=5,
        env={**os.environ, "PYTHONPATH": str(REPO)},
    )
    assert res.returncode == 2 and "FIFO" in res.stdout, res


def test_devices_and_folders_are_refused_and_the_byte_limit_holds(tmp_path):
    with pytest.raises(JaxlrlError, match="character device"):
        read_text("/dev/zero", "task file", max_bytes=1024)
    with pytest.raises(JaxlrlError, match="folder"):
        read_text(tmp_path, "task file")
    big = tmp_path / "big.toml"
    big.write_bytes(b"#" * 2049)
    with pytest.raises(JaxlrlError, match="more than the limit of 2048 bytes"):
        read_text(big, "task file", max_bytes=2048)
    assert read_text(big, "task file", max_bytes=2049) == "#" * 2049


# ---- motion values within their physical range


def test_1e308_in_an_amc_is_refused_at_its_line(cmu_path, tmp_path):
    sk = load_asf(cmu_path / "13.asf")
    lines = (cmu_path / "13_17.amc").read_text().splitlines()
    lines = lines[: lines.index("10")]  # frames 1-9
    bad = next(i for i, ln in enumerate(lines) if ln.startswith("lfemur"))
    parts = lines[bad].split()
    lines[bad] = " ".join([parts[0], "1e308", *parts[2:]])
    amc = tmp_path / "bad.amc"
    amc.write_text("\n".join(lines) + "\n")
    with pytest.raises(JaxlrlError, match="physical range") as err:
        load_amc(amc, sk)
    assert err.value.line == bad + 1 and err.value.field == "lfemur"
    lines[bad] = " ".join(parts)
    amc.write_text("\n".join(lines) + "\n")
    assert np.all(np.isfinite(load_amc(amc, sk)))


def test_a_bvh_frame_time_of_5e_324_is_refused(tmp_path):
    bvh = tmp_path / "t.bvh"
    bvh.write_text(
        "HIERARCHY\nROOT Hips\n{\n  OFFSET 0 0 0\n  CHANNELS 3 Xposition Yposition Zposition\n"
        "  End Site\n  {\n    OFFSET 0 1 0\n  }\n}\nMOTION\nFrames: 1\nFrame Time: 5e-324\n"
        "0 0 0\n"
    )
    with pytest.raises(JaxlrlError, match="Frame Time") as err:
        load_bvh(bvh)
    assert err.value.line == 13


# ---- environment junk and out-of-range seeds: one line, exit 2, nothing made


@pytest.mark.parametrize(
    ("var", "value", "needle"),
    [
        ("MPLBACKEND", "banana", "not a matplotlib backend"),
        ("JAX_PLATFORMS", "banana", "unknown platform(s) banana"),
        ("XLA_FLAGS", "--xla_bogus_flag=1", "Unknown flag in XLA_FLAGS"),
    ],
)
def test_environment_junk_is_one_clean_error(tmp_path, monkeypatch, capsys, var, value, needle):
    from jaxlrl.cli import main

    monkeypatch.setenv(var, value)
    assert main(["fit", "--synthetic", "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and f"[{var}]" in err and needle in err, err
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("seed", ["-1", str(2**70)])
def test_seeds_out_of_range_are_refused_before_anything(tmp_path, capsys, seed):
    from jaxlrl.cli import main

    assert main(["fit", "--synthetic", "--seed", seed, "--out", str(tmp_path / "out")]) == 2
    assert "[--seed]: expected an integer in [0, 2^63 - 1]" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


# ---- through the CLI: a real fit and plan, then edits, flips and links


@pytest.fixture(scope="module")
def planned(tmp_path_factory):
    """A 10-iteration fit and a small SARSA plan of it (in this process)."""
    from jaxlrl.cli import main

    base = tmp_path_factory.mktemp("safety")
    fit = base / "fit"
    assert (
        main(["fit", "--synthetic", "--variations", "3", "--iters", "10", "--out", str(fit)]) == 0
    )
    tasks = base / "t.toml"
    tasks.write_text('[[task]]\nname = "a"\ntarget = { min = [-2, 12, 18], max = [2, 15, 23] }\n')
    run = base / "run"
    argv = ["plan", "--model", str(fit), "--tasks", str(tasks), "--grid", "20", "16"]
    argv += ["--seeds", "2", "--episodes", "30", "--max-move-step", "none", "--no-animate"]
    assert main([*argv, "--out", str(run), "--json"]) == 0
    return fit, run, argv


def _copy(src: Path, dst: Path) -> Path:
    import shutil

    shutil.copytree(src, dst, symlinks=True)
    return dst


@pytest.mark.slow
def test_render_refuses_an_edited_config_naming_the_field(planned, tmp_path, capsys):
    from jaxlrl.cli import main

    _, run, _ = planned
    for field, edit in (
        ("config.grid_shape", lambda c: c["config"].update(grid_shape=[16, 20])),
        ("config.learner.gamma", lambda c: c["config"]["learner"].update(gamma=0.5)),
        ("model", lambda c: c.update(model=str(tmp_path / "other"))),
    ):
        copy = _copy(run, tmp_path / field)
        content = json.loads((copy / "config.json").read_text())
        edit(content)
        (copy / "config.json").write_text(json.dumps(content, indent=2))
        capsys.readouterr()
        assert main(["render", str(copy), "--out", str(tmp_path / f"{field}.out")]) == 2
        err = capsys.readouterr().err
        assert field in err and "changed after the run wrote it" in err, err
        assert not (tmp_path / f"{field}.out").exists()


@pytest.mark.slow
def test_a_flipped_policy_byte_is_named_by_render(planned, tmp_path, capsys):
    from jaxlrl.cli import main

    _, run, _ = planned
    copy = _copy(run, tmp_path / "run")
    data = max(
        (p for p in (copy / "policy").rglob("*") if p.is_file() and p.parent.name == "d"),
        key=lambda p: p.stat().st_size,
    )
    raw = bytearray(data.read_bytes())
    raw[len(raw) // 2] ^= 0x04
    data.write_bytes(bytes(raw))
    capsys.readouterr()
    assert main(["render", str(copy), "--out", str(tmp_path / "out")]) == 2
    assert "does not match its manifest checksum" in capsys.readouterr().err


@pytest.mark.slow
def test_resume_does_not_follow_a_symlinked_exports(planned, tmp_path, capsys):
    from jaxlrl.cli import main

    _, run, argv = planned
    copy = _copy(run, tmp_path / "run")
    import shutil

    shutil.rmtree(copy / "exports")
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    (copy / "exports").symlink_to(elsewhere)
    capsys.readouterr()
    assert main([*argv, "--out", str(copy), "--resume"]) == 2
    assert "symbolic link" in capsys.readouterr().err
    assert list(elsewhere.iterdir()) == []


@pytest.mark.slow
def test_fit_resume_with_another_model_kind_is_refused(planned, capsys):
    from jaxlrl.cli import main

    fit, _, _ = planned
    argv = ["fit", "--synthetic", "--variations", "3", "--iters", "10", "--out", str(fit)]
    capsys.readouterr()
    assert main([*argv, "--model", "gplvm", "--resume"]) == 2
    err = capsys.readouterr().err
    assert "other settings" in err and "fit.model" in err, err


@pytest.mark.slow
def test_a_flipped_byte_in_each_checkpoint_kind_is_detected(planned, tmp_path):
    """model/, fit_state/, policies/ and policy/ of a real fit and plan: one byte flipped in
    the newest step's largest array file is named, never loaded."""
    import warnings

    from jaxlrl import checkpoint

    fit, run, _ = planned
    for kind in (fit / "model", fit / "fit_state", run / "policies", run / "policy"):
        copy = _copy(kind, tmp_path / f"{kind.parent.name}_{kind.name}")
        newest = max(int(p.name) for p in copy.iterdir() if p.name.isdigit())
        data = max(
            (p for p in (copy / str(newest)).rglob("*") if p.is_file() and p.parent.name == "d"),
            key=lambda p: p.stat().st_size,
        )
        raw = bytearray(data.read_bytes())
        raw[len(raw) // 2] ^= 0x01
        data.write_bytes(bytes(raw))
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            try:
                _, _, step = checkpoint.restore(copy)
            except JaxlrlError as err:
                assert "does not match its manifest checksum" in str(err), kind
                continue
        assert step < newest, kind  # fell back to an older intact step, naming the newest
        assert any(f"step {newest}" in str(w.message) for w in caught), kind
