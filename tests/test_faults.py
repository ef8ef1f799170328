"""The fault harness in its small mode (``experiments/faults.py --quick``): every case a clean
error, a correct result or a killed ``plan`` resumed bit-identical, none a failure (silent
result, internal error, data lost)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def test_quick_fault_harness_has_no_failures(tmp_path):
    out = tmp_path / "faults.json"
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    res = subprocess.run(
        [sys.executable, str(REPO / "experiments" / "faults.py"), "--quick", "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=600,
        env=env,
    )
    result = json.loads(out.read_text())
    assert res.returncode == 0 and result["counts"]["failure"] == 0, result["failures"]
    assert result["cases"] >= 150
    families = {r["case"].split()[0] for r in result["rows"]}
    assert {"flip", "edit", "symlinked", "--overwrite", "second", "env", "kill"} <= families
    kills = [r for r in result["rows"] if r["case"].startswith("kill plan")]
    assert kills and all(r["outcome"] == "resumed_identical" for r in kills)
    flips = [r for r in result["rows"] if r["case"].startswith("flip")]
    assert flips and all(r["outcome"] in ("clean_error", "correct") for r in flips)
