"""RunDir: the one owner of a run folder (creation, config.json, summary.json)."""

from __future__ import annotations

import json
import shutil

import pytest

from jaxlrl.errors import JaxlrlError
from jaxlrl.pipeline import PlanConfig, RunDir, demo_task_file


def test_create_refuses_a_non_empty_folder_unless_resume_or_overwrite(tmp_path):
    out = tmp_path / "run"
    run = RunDir.create(out, default_name="t")
    assert run.path == out.resolve() and out.is_dir() and not run.resume
    (out / "x").write_text("1")
    with pytest.raises(JaxlrlError, match="not empty") as err:
        RunDir.create(out, default_name="t")
    assert err.value.field == "--out"
    with pytest.raises(JaxlrlError, match="nothing to resume"):
        RunDir.create(out, default_name="t", resume=True)
    assert RunDir.create(out, default_name="t", overwrite=True).path == out.resolve()
    assert not (out / "x").exists()
    # an empty folder can be resumed where the caller allows it (a fit killed early)
    assert RunDir.create(
        out, default_name="t", resume=True, marker="fit_state", resume_empty=True
    ).resume
    (tmp_path / "file").write_text("")
    with pytest.raises(JaxlrlError, match="not a folder"):
        RunDir.create(tmp_path / "file", default_name="t")
    with pytest.raises(JaxlrlError, match="--out"):
        RunDir.create(None, default_name="t", resume=True)


def test_config_is_written_read_back_and_checked_on_resume(tmp_path):
    cfg = PlanConfig(seeds=3, learner={"episodes": 20}, grid_shape=(10, 8))
    tf = demo_task_file(seeds=3)
    run = RunDir.create(tmp_path / "run", default_name="t")
    run.write_config(cfg, tf, model=tmp_path / "m")
    saved_cfg, saved_tf, model = run.read_config()
    assert saved_cfg == cfg and model == tmp_path / "m"
    assert saved_tf.to_dict() == tf.to_dict() and saved_tf.offset == tf.offset
    resumed = RunDir.create(run.path, default_name="t", resume=True)
    resumed.write_config(cfg, tf)  # same arguments: accepted, file untouched
    with pytest.raises(JaxlrlError, match="differ"):
        resumed.write_config(PlanConfig(seeds=4, grid_shape=(10, 8)), tf)
    assert RunDir.open(run.path).config_path == run.config_path
    with pytest.raises(JaxlrlError, match="config.json is missing"):
        RunDir.open(tmp_path)


def test_a_command_without_resume_is_not_told_to_pass_it(tmp_path):
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "x.png").write_text("")
    with pytest.raises(JaxlrlError) as err:
        RunDir.create(tmp_path / "out", default_name="render", resumable=False)
    assert "--overwrite" in err.value.message and "--resume" not in err.value.message
    with pytest.raises(JaxlrlError, match="pass --resume to continue it"):
        RunDir.create(tmp_path / "out", default_name="plan")


def test_summary_is_written_once(tmp_path):
    run = RunDir.create(tmp_path / "run", default_name="t")
    run.write_summary({"tasks": []})
    assert json.loads(run.summary_path.read_text()) == {"tasks": []}
    with pytest.raises(JaxlrlError, match="already written"):
        run.write_summary({"tasks": [1]})


def test_lock_is_held_and_renewed_and_links_are_not_followed(tmp_path):
    import os

    from jaxlrl.pipeline.rundir import LOCK_FILE

    out = tmp_path / "run"
    run = RunDir.create(out, default_name="t")
    lock = out / LOCK_FILE
    assert lock.read_text().strip() == str(os.getpid())
    (out / "x").write_text("1")
    again = RunDir.create(out, default_name="t", overwrite=True)  # same process: same owner
    assert lock.exists() and not (out / "x").exists() and again.path == run.path
    shutil.rmtree(out)  # deleted behind the owner's back and made again: locked afresh
    RunDir.create(out, default_name="t")
    assert (out / LOCK_FILE).read_text().strip() == str(os.getpid())
    keep = tmp_path / "keep"
    keep.mkdir()
    (keep / "k").write_text("mine")
    (out / "inner").symlink_to(keep)  # a link inside the folder is removed, not followed
    RunDir.create(out, default_name="t", overwrite=True)
    assert (keep / "k").read_text() == "mine" and not (out / "inner").exists()
    (tmp_path / "link").symlink_to(keep)
    with pytest.raises(JaxlrlError, match="symbolic link"):
        RunDir.create(tmp_path / "link", default_name="t", overwrite=True)
    assert (keep / "k").exists()
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("x")
    with pytest.raises(JaxlrlError, match="not empty"):
        RunDir.create(mine, default_name="t")
    assert sorted(p.name for p in mine.iterdir()) == ["notes.txt"]  # refused: untouched
    (tmp_path / "file").write_text("")
    with pytest.raises(JaxlrlError, match="regular file"):
        RunDir.create(tmp_path / "file" / "sub", default_name="t")
    assert not (tmp_path / "file" / "sub").exists()


@pytest.mark.parametrize(
    ("field", "value", "needle"),
    [
        ("seeds", "many", "expected int"),
        ("seeds", 0, "positive integer"),
        ("fit_iters", 2.5, "expected int"),
        ("grid_shape", [10, "8"], "two integer grid sizes"),
        ("grid_shape", 7, "expected list or tuple"),
        ("amc", ["a.amc", 3], "list of file names"),
        ("max_move_step", True, "expected number"),
        ("learner", [1], "expected dict or LearnerConfig"),
        ("solver", "astar", "sarsa, dp"),
    ],
)
def test_config_json_is_read_through_the_configs_own_schema(tmp_path, field, value, needle):
    """One schema: ``PlanConfig`` refuses a value (naming the field), and ``config.json``
    holding the same value is refused by the same check (naming ``config.<field>``)."""
    with pytest.raises(JaxlrlError, match=needle) as direct:
        PlanConfig(**{field: value})
    assert direct.value.field == field
    run = RunDir.create(tmp_path / "run", default_name="t")
    run.write_config(PlanConfig(seeds=2, grid_shape=(10, 8)), demo_task_file(seeds=2))
    saved = json.loads(run.config_path.read_text())
    saved["config"][field] = value
    (tmp_path / "copy").mkdir()
    (tmp_path / "copy" / "config.json").write_text(json.dumps(saved))  # no marker: unrecorded
    with pytest.raises(JaxlrlError, match=needle) as err:
        RunDir.open(tmp_path / "copy").read_config()
    assert err.value.field == f"config.{field}" and err.value.file.endswith("config.json")
    saved["config"][field] = PlanConfig(seeds=2, grid_shape=(10, 8)).to_dict()[field]
    (tmp_path / "copy" / "config.json").write_text(json.dumps(saved))
    cfg, _, _ = RunDir.open(tmp_path / "copy").read_config()  # the control: accepted again
    assert cfg == PlanConfig(seeds=2, grid_shape=(10, 8))
