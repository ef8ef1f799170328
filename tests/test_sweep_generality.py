"""The generality benchmark as a sweep: one small capture cell of
``experiments/generality.py``'s :func:`sweep_spec` run by ``jaxlrl sweep`` (a local Ray
instance on this machine, started and stopped by the command) gives the rows of
generality's own :func:`capture_row` for the same capture (statuses, success, return
ratios, optimal returns, path lengths and path measures, the per-capture summary); and
the sampled targets (:func:`jaxlrl.pipeline.sample_tasks`) lie in the plan's own move
graph, which the graph without the move limit does not guarantee."""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from threadpoolctl import threadpool_limits

from jaxlrl import motion
from jaxlrl import pipeline as P
from jaxlrl.pipeline.config import learner_config
from jaxlrl.pipeline.plan import prepare_tasks
from jaxlrl.pipeline.targets import reachable_pool
from jaxlrl.pipeline.taskfile import parse_task_dict

REPO = Path(__file__).resolve().parents[1]
EXPERIMENTS = REPO / "experiments"

#: The small cell: a short, fast embedded capture, a short fit, few boxes, seeds, episodes.
SOURCE = motion.DataSource(seed=1, variations=2, speed=2.0)
ITERS, SAMPLED, SEEDS, LEARNER = 10, 6, 4, {"episodes": 60}


def _script(name: str):
    sys.path.insert(0, str(EXPERIMENTS))
    try:
        return __import__(name)
    finally:
        sys.path.remove(str(EXPERIMENTS))


@pytest.fixture(scope="module")
def small():
    """A fit and grid of :data:`SOURCE` (the planner's grid and move limit)."""
    ds = motion.load_dataset(SOURCE)
    cfg = P.PlanConfig(fit_iters=ITERS, seeds=SEEDS, learner=learner_config(LEARNER))
    model, _ = P.fit_latent(ds, cfg)
    return ds, model, P.build_grid(model, ds, cfg), cfg


def _reachable(small, tasks, cfg) -> list[bool]:
    ds, model, grid, _ = small
    tf = parse_task_dict({"task": tasks}, file="<sampled>")
    prep = prepare_tasks(model, ds, grid, tf, cfg)
    return [r.reachable for r in prep.reach]


def test_sampled_targets_are_in_the_plans_move_graph(small):
    """Every box drawn is reachable in the plan's MDP (its move limit applied); the control:
    the same draw on the graph without the limit, planned with it, has unreachable boxes."""
    ds, model, grid, cfg = small
    # a tight limit (half a frame step per move: on this small fit the planner's 2 cuts off
    # no confident state) and small boxes (a box holds little beside its own state)
    strict = dataclasses.replace(cfg, max_move_step=0.5)
    kw = {"n": 24, "seed": 0, "size": [1, 1, 1], "obstacles": 0.0}
    tasks = P.sample_tasks(model, ds, grid, strict, **kw)
    assert all(_reachable(small, tasks, strict))
    loose = P.sample_tasks(model, ds, grid, dataclasses.replace(cfg, max_move_step=None), **kw)
    assert not all(_reachable(small, loose, strict))
    # size, obstacles, determinism
    assert P.sample_tasks(model, ds, grid, strict, **kw) == tasks
    for t in P.sample_tasks(model, ds, grid, cfg, n=4):
        assert np.subtract(t["target"]["max"], t["target"]["min"]) == pytest.approx([4, 3, 5])
    half = P.sample_tasks(model, ds, grid, cfg, n=6, seed=0, size=[2, 2, 2], obstacles=0.5)
    assert ["obstacles" in t for t in half] == [False, True] * 3


def test_no_sampled_box_holds_the_start(small):
    """Boxes so large that few states lie a diagonal away (the draw falls back to the whole
    pool): none holds the start's effector position, so the plan takes every one of them;
    the control: half the pool's states have a box that would hold it."""
    ds, model, grid, cfg = small
    pool, eff, start = reachable_pool(model, ds, grid, cfg)
    size = np.full(3, 2.0 * np.median(np.abs(eff[pool] - eff[start]).max(axis=1)))
    inside = (np.abs(eff[pool] - eff[start]) <= size / 2).all(axis=1)
    assert inside.any() and not inside.all()
    far = np.linalg.norm(eff[pool] - eff[start], axis=1) > np.linalg.norm(size)
    n = int(far.sum()) + 16  # more than lie a diagonal away: the fallback draws
    tasks = P.sample_tasks(model, ds, grid, cfg, n=n, seed=0, size=size, obstacles=0.0)
    for t in tasks:
        lo, hi = np.asarray(t["target"]["min"]), np.asarray(t["target"]["max"])
        assert not ((lo <= eff[start]) & (eff[start] <= hi)).all()
    assert len(_reachable(small, tasks, cfg)) == n


def test_sample_tasks_names_a_bad_setting(small):
    from jaxlrl.errors import JaxlrlError

    ds, model, grid, cfg = small
    for kw, field in (({"n": 0}, "n"), ({"n": 2, "size": [1, 0, 1]}, "size")):
        with pytest.raises(JaxlrlError) as info:
            P.sample_tasks(model, ds, grid, cfg, **kw)
        assert info.value.field == field
    with pytest.raises(JaxlrlError) as info:
        P.sample_tasks(model, ds, grid, cfg, n=2, obstacles=1.5)
    assert info.value.field == "obstacles"


#: Numbers exact on both sides: counts, flags, returns and their ratios (the same grid and
#: learners); other floats are measured on poses against the training frames, which the
#: sweep reads back from its fit folder (standardised Y x std + mean): equal to 1e-9.
EXACT = {"success_rate", "return_ratio", "optimal_fraction", "settled_fraction"}
EXACT |= {"optimal_return", "penalty_scale", "return_ratio_min", "success_rate_min"}


def _same(x: dict, y: dict, what: str) -> None:
    assert x.keys() == y.keys(), what
    for k in x:
        if isinstance(x[k], float) and isinstance(y[k], float) and k not in EXACT:
            assert x[k] == pytest.approx(y[k], rel=1e-9, abs=1e-12), (what, k)
        else:
            assert x[k] == y[k], (what, k)


def test_generality_cell_through_the_sweep_equals_the_script(tmp_path):
    """One capture through ``jaxlrl sweep`` (the spec generality writes) vs
    ``generality.capture_row`` of the same capture: every row number equal (the script on
    the sweep worker's BLAS threads, one: see ``test_sweep_studies.as_in_the_worker``)."""
    pytest.importorskip("ray", reason="the cluster extra: pip install -e '.[cluster]'")
    gen = _script("generality")
    cap = _script("_captures").Capture("embedded_small", SOURCE, "a small embedded capture")
    spec = tmp_path / "generality.toml"
    spec.write_text(
        gen.sweep_spec([cap], iters=ITERS, sampled=SAMPLED, seeds=SEEDS, learner=LEARNER)
    )
    out = tmp_path / "sweep"
    env = {**os.environ, "PYTHONPATH": str(REPO), "MPLBACKEND": "Agg"}
    res = subprocess.run(
        [sys.executable, "-m", "jaxlrl.cli", "sweep", str(spec), "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=900,
        env=env,
    )
    assert res.returncode == 0, res.stderr[-2000:]
    got = gen.sweep_rows(out)["embedded_small"]
    with threadpool_limits(limits=1, user_api="blas"):
        want = gen.capture_row(
            cap.name,
            lambda: motion.load_dataset(SOURCE),
            iters=ITERS,
            sampled=SAMPLED,
            seeds=SEEDS,
            learner=LEARNER,
        )
    assert len(got["tasks"]) == 4 + SAMPLED
    assert [r["name"] for r in got["tasks"]][:4] == ["a", "b", "c", "d"]
    for x, y in zip(got["tasks"], want["tasks"], strict=True):
        _same(x, y, x["name"])
    _same(got["summary"], want["summary"], "summary")
    # the control: the rows tell tasks apart (statuses and ratios are not all alike)
    assert len({json.dumps(r["optimal_return"]) for r in got["tasks"]}) > 1


def test_committed_spec_is_the_benchmarks_embedded_captures(tmp_path):
    """``experiments/sweeps/generality_embedded.toml`` expands to the cells of
    ``generality.sweep_spec`` over the benchmark's embedded captures, at its full settings,
    each data table the capture's own :class:`~jaxlrl.motion.DataSource`."""
    from jaxlrl import sweep
    from jaxlrl.sweep import boundary

    gen = _script("generality")
    caps = [c for c in _script("_captures").captures(tmp_path, cmu=tmp_path) if c.source]
    names = ["seed1", "seed2", "scale0.85", "scale1.15", "speed0.5", "speed2"]
    assert [c.name for c in caps] == [f"embedded_{s}" for s in names]
    text = gen.sweep_spec(caps, iters=gen.FIT_ITERS, sampled=gen.SAMPLED, seeds=32)
    want = sweep.parse_sweep_text(text, file=str(tmp_path / "g.toml"))
    got = sweep.load_sweep_spec(EXPERIMENTS / "sweeps" / "generality_embedded.toml")
    assert got.to_dict()["cells"] == want.to_dict()["cells"] and len(got.cells) == 6
    sources = {c.name: c.source for c in caps}
    for cell in got.cells:
        assert boundary.data_source(cell.fit.data) == sources[cell.axes["data"]]
