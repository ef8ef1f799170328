"""SIGKILL + ``--resume`` of ``jaxlrl fit``, ``jaxlrl plan`` and ``jaxlrl demo`` subprocesses
(the core of ``experiments/kill_resume.py``): a fit killed mid-optimisation, a plan killed
mid-learning, a plan killed mid-learning whose newest checkpoint step is then truncated
(resume falls back a step), and a demo killed mid-run. Every kill waits for an event (a
checkpoint step on disk), never for a fixed time; every resumed run ends bit-identical to an
uninterrupted one."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

_HARNESS = Path(__file__).resolve().parents[1] / "experiments" / "kill_resume.py"

#: a small demo: 2 variations, a short fit, a coarse grid, few learners
DEMO = [
    "demo",
    "--variations",
    "2",
    "--fit-iters",
    "4",
    "--grid",
    "10",
    "8",
    "--max-move-step",
    "none",
    "--seeds",
    "1",
    "--episodes",
    "20",
    "--no-animate",
]
#: summary keys that measure time (they differ between any two runs)
CLOCKS = {"wall_s", "plan_wall_s", "fit_s", "timings"}  # seconds, not results


def _harness():
    spec = importlib.util.spec_from_file_location("kill_resume", _HARNESS)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.slow
def test_kill_resume_is_bit_identical_and_restorable(tmp_path):
    K = _harness()
    case = K.make_case(quick=True, optimizer="adam")  # Adam compiles in seconds
    case["episodes"] = 40
    res = K.run_all(
        True,
        tmp_path,
        points=[("fit", ["mid"]), ("plan", ["mid"])],
        damage=[("plan", "truncate")],
        case=case,
        check_rerun=False,
    )
    assert [rec["kind"] for rec in res["details"]] == ["fit", "plan", "plan"]
    for rec in res["details"]:
        assert rec["completed"], rec
        assert all(k and not k.get("missed") for k in rec["kills"]), rec["kills"]
        assert rec["bit_identical"], rec
        assert rec["restorable"]["ok"] and not rec["leftover_tmp"], rec
        assert all(k["restorable_after_kill"]["ok"] for k in rec["kills"]), rec["kills"]
    dmg = res["details"][-1]
    assert dmg["fallback_step"] == dmg["expected_fallback_step"] is not None
    assert dmg["error_names_step"], dmg
    assert res["resumed_cleanly"] == res["kill_points_tried"] == 3


def _summary(run: Path) -> dict:
    """summary.json less its clocks and anything naming the run's own folder."""
    s = json.loads((run / "summary.json").read_text())
    return {k: v for k, v in s.items() if k not in CLOCKS and str(run) not in json.dumps(v)}


@pytest.mark.slow
def test_demo_killed_mid_run_resumes_bit_identical(tmp_path):
    K = _harness()
    ref = tmp_path / "ref"
    child = K.Child([*DEMO, "--out", str(ref)], None)
    assert child.wait() == 0, child.tail()
    run = tmp_path / "killed"
    child = K.Child([*DEMO, "--out", str(run)], None)
    fit_state = run / "fit_state"
    # the first complete fit checkpoint step: the run is past its start and far from done
    landed = K._wait_until(child, lambda: K._steps(fit_state) and not K._tmp_dirs(fit_state))
    assert landed and child.alive(), child.tail()
    child.kill()
    assert not (run / "summary.json").exists() and not (run / "policy").exists()
    child = K.Child([*DEMO, "--out", str(run), "--resume"], None)
    assert child.wait() == 0, child.tail()
    for kind in ("fit", "plan"):  # model.arrays, then every BatchResult field
        same, differing = K.bit_equal(K.final_arrays(kind, ref), K.final_arrays(kind, run))
        assert same, (kind, differing)
    assert _summary(run) == _summary(ref)
