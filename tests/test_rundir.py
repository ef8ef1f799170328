"""RunDir: the one owner of a run folder (creation, config.json, summary.json)."""

from __future__ import annotations

import json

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


def test_summary_is_written_once(tmp_path):
    run = RunDir.create(tmp_path / "run", default_name="t")
    run.write_summary({"tasks": []})
    assert json.loads(run.summary_path.read_text()) == {"tasks": []}
    with pytest.raises(JaxlrlError, match="already written"):
        run.write_summary({"tasks": [1]})
