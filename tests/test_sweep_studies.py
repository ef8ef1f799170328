"""The studies as sweeps: cells of a reduced ``experiments/sweeps`` spec run through
``jaxlrl sweep`` (a local Ray instance on this machine, started and stopped by the command)
give the same numbers as the scripts' own functions for the same cells
(``experiments/exp2_punching.py``'s ``_plan_with``, ``experiments/calibrate.py``'s ``_one``):
every outcome, count and return ratio equal, the pose distances to 1e-9 relative
(:func:`_assert_same`), and the committed specs expand to the scripts' cells."""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from threadpoolctl import threadpool_limits

pytest.importorskip("ray", reason="the cluster extra: pip install -e '.[cluster]'")

from jaxlrl import motion  # noqa: E402
from jaxlrl import pipeline as P  # noqa: E402
from jaxlrl import sweep as S  # noqa: E402
from jaxlrl.pipeline.config import learner_config  # noqa: E402
from jaxlrl.pipeline.metrics import joint_step  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
EXPERIMENTS = REPO / "experiments"
SWEEPS = EXPERIMENTS / "sweeps"

#: The reduced study: Experiment 2's GPDM cell and calibrate's "excess c=2" reward cell on a
#: small embedded set, a short fit, few seeds and episodes (the scripts' settings otherwise).
VARIATIONS, ITERS, SEEDS, EPISODES = 2, 10, 4, 60
#: CPUs of each cell's Ray task: its worker runs OpenBLAS on that many threads
CPUS = 1
SPEC = f"""\
name = "studies_reduced"
combine = "list"
cpus_per_cell = {CPUS}
[[data]]
name = "synthetic"
source = "embedded"
seed = 0
variations = {VARIATIONS}
frames = 40
[[model]]
name = "gpdm"
kind = "gpdm"
iters = {ITERS}
[[tasks]]
name = "paper"
paper = true
seeds = {SEEDS}
[[learner]]
name = "short"
episodes = {EPISODES}
[[reward]]
name = "planner"
[[reward]]
name = "excess_c2"
variance_scale = "excess"
variance_weight = 1.0
confidence_penalty = 2.0
[[cell]]
reward = "planner"
[[cell]]
reward = "excess_c2"
"""

#: calibrate's own per-task numbers beside the summary's (the exact optimum's path, seeds
#: settled by episode 100): not in a plan's summary
CALIBRATE_ONLY = {"optimum_path", "converged_by_100", "converged_p95"}


def _assert_same(got: list[dict], want: list[dict]) -> None:
    """Every count, flag, name, episode, path length and return ratio equal; the distances
    measured on poses (FK of the path and of the training frames) equal to 1e-9 relative:
    the sweep plans as ``jaxlrl plan`` does, in a worker with its own XLA devices and
    threads, on the frames its fit folder stores (read back as standardised Y x std + mean),
    so such a distance can differ from the script's in its last digits."""
    for x, y in zip(got, want, strict=True):
        assert x.keys() == y.keys()
        for k in x:
            if isinstance(x[k], float) and isinstance(y[k], float) and k not in EXACT:
                assert x[k] == pytest.approx(y[k], rel=1e-9, abs=1e-12), (x["name"], k)
            else:
                assert x[k] == y[k], (x["name"], k)


#: float numbers that are exact on both sides (ratios of returns, counts over seeds)
EXACT = {"success_rate", "return_ratio", "optimal_fraction", "settled_fraction"}


def _script(name: str):
    sys.path.insert(0, str(EXPERIMENTS))
    try:
        return __import__(name)
    finally:
        sys.path.remove(str(EXPERIMENTS))


def _norm(overrides: dict) -> str:
    """Overrides as canonical JSON, numbers as floats (``0`` and ``0.0`` alike)."""
    num = (int, float)
    return json.dumps(
        {
            k: float(v) if isinstance(v, num) and not isinstance(v, bool) else v
            for k, v in overrides.items()
        },
        sort_keys=True,
    )


def _common(got: list[dict], want: list[dict]) -> tuple[list[dict], list[dict]]:
    """Both sides' task rows on the numbers both report (at least the main metrics)."""
    keys = set(got[0]) & set(want[0])
    assert {"name", "success_rate", "return_ratio", "path_length", "converged_episode"} <= keys
    return [{k: r[k] for k in keys} for r in got], [{k: r[k] for k in keys} for r in want]


@pytest.fixture(scope="module")
def swept(tmp_path_factory) -> Path:
    """The reduced spec run by ``jaxlrl sweep`` (a local Ray instance, bounded in time)."""
    root = tmp_path_factory.mktemp("studies")
    (root / "spec.toml").write_text(SPEC)
    out = root / "sweep"
    env = {**os.environ, "PYTHONPATH": str(REPO), "MPLBACKEND": "Agg"}
    res = subprocess.run(
        [sys.executable, "-m", "jaxlrl.cli", "sweep", str(root / "spec.toml"), "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=900,
        env=env,
    )
    assert res.returncode == 0, res.stderr[-2000:]
    return out


def _cell_summary(out: Path, reward: str) -> dict:
    rows = json.loads((out / "sweep.json").read_text())["cells"]
    (cell,) = [r for r in rows if r["reward"] == reward]
    assert cell["status"] == "done", cell
    return json.loads((out / "cells" / cell["id"] / "summary.json").read_text())


def as_in_the_worker():
    """The script's side on the BLAS threads of the sweep's worker (:data:`CPUS`; the worker
    pins OpenBLAS to its task's CPUs, :func:`jaxlrl.sweep.worker_env`). A fit's parameters
    do not depend on the thread count, but the factors the fitted model caches (the
    Cholesky factor of ``K_Y`` and ``K_Y⁻¹Y``: LAPACK through SciPy's OpenBLAS) differ in
    their last digits, and so do the grid's variances and poses predicted from them; with
    the planner's reaching rule a task no learner reaches (task a here) has a return made
    of continuous penalties, so its return ratio differs in the 14th digit between 1 and 2
    threads."""
    return threadpool_limits(limits=CPUS, user_api="blas")


def _script_config(**kw) -> P.PlanConfig:
    return P.PlanConfig(
        data_variations=VARIATIONS,
        fit_iters=ITERS,
        seeds=SEEDS,
        learner=learner_config({"episodes": EPISODES}),
        **kw,
    )


def test_exp2_cell_through_the_sweep_equals_the_script(swept, tmp_path):
    """Experiment 2's GPDM cell: ``_plan_with`` of the script vs the sweep's cell."""
    exp2 = _script("exp2_punching")
    cfg = _script_config()
    ds = P.load_dataset(cfg)
    step = joint_step(motion.fk_numpy(ds.skeleton, ds.Y), np.asarray(ds.seq_starts))
    task_file = P.paper_task_file(seeds=SEEDS)
    args = argparse.Namespace(data="synthetic")
    with as_in_the_worker():
        want = exp2._plan_with("gpdm", args, tmp_path, cfg, ds, task_file, step)
    got = _cell_summary(swept, "planner")
    a, b = _common(got["tasks"], want["tasks"])
    _assert_same(a, b)
    fit = json.loads(next((swept / "fits").glob("*/fit.json")).read_text())
    assert fit["objective"] == want["objective"] and fit["n_iters"] == want["fit_iters"]


def test_calibrate_cell_through_the_sweep_equals_the_script(swept):
    """calibrate's "excess c=2" reward setting: ``_one`` of the script vs the sweep's cell."""
    cal = _script("calibrate")
    cfg = _script_config()
    ds = P.load_dataset(cfg)
    task_file = P.paper_task_file(seeds=SEEDS)
    step = joint_step(motion.fk_numpy(ds.skeleton, ds.Y), np.asarray(ds.seq_starts))
    label, reward = next(s for s in cal.SETTINGS if s[0] == "excess c=2")
    # calibrate keeps the planner's learner; the reduced study shortens its episodes
    cfg = dataclasses.replace(cfg, learner=learner_config({"episodes": EPISODES}))
    with as_in_the_worker():
        model, _ = P.fit_latent(ds, cfg)
        grid = P.build_grid(model, ds, cfg)
        want = cal._one(
            label, reward, model, ds, grid, cfg, task_file, step, {"episodes": EPISODES}
        )
    got = _cell_summary(swept, "excess_c2")
    rows = [{k: v for k, v in r.items() if k not in CALIBRATE_ONLY} for r in want["tasks"]]
    a, b = _common(got["tasks"], rows)
    _assert_same(a, b)
    assert set(b[0]) == set(rows[0])  # every number calibrate reports
    # the positive control: another reward gives other numbers on the same fit
    other, _ = _common(_cell_summary(swept, "planner")["tasks"], rows)
    assert other != a


def test_committed_specs_expand_to_the_scripts_cells():
    """``calibrate_synthetic.toml``: one cell per SETTINGS and LEARNERS row of the script,
    with the same overrides; ``exp2_synthetic.toml``: the script's models, seeds, data and
    fit budget."""
    cal = _script("calibrate")
    exp2 = _script("exp2_punching")
    spec = S.load_sweep_spec(SWEEPS / "calibrate_synthetic.toml")
    rewards = sorted(_norm(c.reward) for c in spec.cells if c.reward)
    assert rewards == sorted(_norm(r) for _, r in cal.SETTINGS)
    learners = sorted(_norm(c.learner) for c in spec.cells if not c.reward)
    assert learners == sorted(_norm(o) for _, o in cal.LEARNERS)
    assert {c.fit.model["iters"] for c in spec.cells} == {cal.FIT_ITERS}
    spec = S.load_sweep_spec(SWEEPS / "exp2_synthetic.toml")
    assert [c.fit.model["kind"] for c in spec.cells] == ["gpdm", "gplvm", "pca"]
    assert {c.fit.model["iters"] for c in spec.cells} == {exp2.FIT_ITERS}
    # the ablation's one fixed move limit (exp2_punching.py: move_limit_rule="fixed")
    assert {c.grid.get("move_limit_rule") for c in spec.cells} == {"fixed"}
    assert {c.tasks["seeds"] for c in spec.cells} == {32}
    (data,) = {json.dumps(c.fit.data, sort_keys=True) for c in spec.cells}
    want = P.PlanConfig()
    assert json.loads(data)["variations"] == want.data_variations
    assert json.loads(data)["seed"] == want.data_seed
