"""A plan split into task slices and merged (``jaxlrl.sweep.boundary``, in this process: the
Ray side is ``tests/test_sweep.py``) under the default adaptive budget, where each slice
stops when its own tasks have settled: the merge plans the slices that stopped early again
to the whole plan's stop and equals the single-process plan, learner for learner."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from jaxlrl import rl
from jaxlrl.pipeline import RunDir
from jaxlrl.pipeline.policy import load_policy
from jaxlrl.sweep import boundary
from jaxlrl.sweep.spec import parse_sweep_text

#: One fit, six sampled boxes (some behind an obstacle) planned whole and in two slices;
#: no learner table, so the budget is the planner's adaptive one.
SPEC = """\
name = "adaptive-split"
combine = "list"
[[data]]
name = "synth"
variations = 3
frames = 40
[[model]]
name = "gpdm"
iters = 30
[[tasks]]
name = "whole"
sample = { n = 6, seed = 3, size = [1.0, 1.0, 1.0], obstacles = 0.5 }
seeds = 4
[[tasks]]
name = "halves"
sample = { n = 6, seed = 3, size = [1.0, 1.0, 1.0], obstacles = 0.5 }
seeds = 4
slices = 2
[[grid]]
name = "g40"
shape = [40, 32]
max_move_step = "none"
[[cell]]
tasks = "halves"
[[cell]]
tasks = "whole"
"""


def _summary(run: Path) -> dict:
    s = json.loads((run / "summary.json").read_text())
    for key in ("wall_s", "plan_wall_s", "model_dir", "timings"):
        s.pop(key, None)
    return s


@pytest.mark.slow
def test_adaptive_slices_merge_into_the_single_process_plan(tmp_path):
    spec = parse_sweep_text(SPEC, file="spec.toml", base=tmp_path)
    halves, whole = spec.cells
    model = tmp_path / "fit"
    boundary.run_fit(halves.fit, model)
    boundary.run_plan(whole, model, tmp_path / "whole")
    parts = boundary.slice_bounds(boundary.cell_task_count(halves), halves.slices)
    dirs = [tmp_path / f"slice{k}" for k in range(len(parts))]
    stops = []
    for d, part in zip(dirs, parts):
        rows = boundary.run_plan(halves, model, d, tasks=part)["tasks"]
        stops.append({r["episodes_run"] for r in rows})
    assert all(len(s) == 1 for s in stops)
    stops = [s.pop() for s in stops]
    # the case this test is for: the slices stop at different blocks on their own
    assert len(set(stops)) == 2, stops
    merged = tmp_path / "merged"
    boundary.merge_slices(halves, model, dirs, merged)
    a = load_policy(RunDir.open(tmp_path / "whole"))
    b = load_policy(RunDir.open(merged))
    for field in rl.BatchResult._fields:
        np.testing.assert_array_equal(
            np.asarray(getattr(a, field)), np.asarray(getattr(b, field)), err_msg=field
        )
    assert _summary(tmp_path / "whole") == _summary(merged)
    record = json.loads((merged / "slices.json").read_text())
    assert record["stop_episodes"] == max(stops) == a.steps.shape[1]
    early = dirs[int(np.argmin(stops))]
    assert record["replanned"] == [str(early.with_name(f"{early.name}.to{max(stops)}"))]
