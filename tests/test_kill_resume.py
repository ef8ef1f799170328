"""SIGKILL + ``--resume`` of ``jaxlrl fit`` and ``jaxlrl plan`` subprocesses (the core of
``experiments/kill_resume.py``): a fit killed mid-optimisation, and a plan killed
mid-learning whose newest checkpoint step is then truncated (resume falls back a step)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

_HARNESS = Path(__file__).resolve().parents[1] / "experiments" / "kill_resume.py"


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
        points=[("fit", ["mid"])],
        damage=[("plan", "truncate")],
        case=case,
        check_rerun=False,
    )
    for rec in res["details"]:
        assert rec["completed"], rec
        assert all(k and not k.get("missed") for k in rec["kills"]), rec["kills"]
        assert rec["bit_identical"], rec
        assert rec["restorable"]["ok"] and not rec["leftover_tmp"], rec
        assert all(k["restorable_after_kill"]["ok"] for k in rec["kills"]), rec["kills"]
    dmg = res["details"][-1]
    assert dmg["fallback_step"] == dmg["expected_fallback_step"] is not None
    assert dmg["error_names_step"], dmg
    assert res["resumed_cleanly"] == res["kill_points_tried"] == 2
