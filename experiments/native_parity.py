"""The native SARSA(λ) kernel against the pure-JAX step where learners diverge.

A 50×40 grid (8 moves) with a confident band, a target box and an obstacle, two tasks, 32
seeds each, the planner's learner settings with λ = 0.95 (the calibration's "Q0=10, l=.95"
row: accumulating traces, α = 0.5, γλ = 0.94, a ring of K = 169 slots): ``run_batch`` with
``kernel="xla"`` and ``kernel="native"``, every output compared learner by learner (NaN equal
to NaN), and how many learners' Q-tables diverged (|Q| > 10⁶, or inf/NaN; every return here is
below 10 / (1 − γ) = 10³).

Run: ``python experiments/native_parity.py``; writes
``experiments/results/native_parity.json``.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402
from _common import RESULTS, write_json  # noqa: E402

from jaxlrl import rl  # noqa: E402
from jaxlrl.pipeline.config import PLAN_LEARNER_DEFAULTS  # noqa: E402
from jaxlrl.rl import native  # noqa: E402

NX, NY, SEEDS = 50, 40, 32


def _tasks():
    rng = np.random.default_rng(0)
    ix, iy = np.meshgrid(np.arange(NX), np.arange(NY), indexing="ij")
    band = np.abs(iy - NY // 2).reshape(-1) > 3
    var = 0.01 + 0.2 * rng.random(NX * NY) * band
    eff = np.stack([ix, iy, 0 * ix], -1).reshape(-1, 3).astype(float)
    mdp = rl.make_grid_mdp((NX, NY), var, eff)
    rc = rl.RewardConfig(variance_weight=3.0, target_reward=10.0, step_reward=-0.05)
    target = rl.Box((NX - 3.5, NY // 2 - 1.5, -1), (NX - 0.5, NY // 2 + 1.5, 1))
    wall = rl.Box((NX / 2 - 1, NY // 2 - 2, -1), (NX / 2 + 1, NY // 2 + 2, 1))
    tasks = rl.stack_tasks(
        [
            rl.compile_task(mdp, rl.Task("open", target), rc),
            rl.compile_task(mdp, rl.Task("wall", target, obstacles=(wall,)), rc),
        ]
    )
    return mdp, tasks, np.full(2, NY // 2)


def main() -> None:
    mdp, tasks, starts = _tasks()
    cfg = rl.LearnerConfig(**{**PLAN_LEARNER_DEFAULTS, "lam": 0.95})
    seeds = list(range(SEEDS))
    runs = {
        k: rl.run_batch(mdp, tasks, starts, seeds, dataclasses.replace(cfg, kernel=k))
        for k in ("xla", "native")
    }
    ref, nat = runs["xla"], runs["native"]
    differ = {}
    for name in ref._fields:
        a, b = np.asarray(getattr(ref, name)), np.asarray(getattr(nat, name))
        if a.ndim and a.shape[0] == 2 * SEEDS:
            differ[name] = [i for i in range(a.shape[0]) if not np.array_equal(a[i], b[i], True)]
        else:
            differ[name] = [] if np.array_equal(a, b, True) else ["all"]
    q = np.asarray(ref.q).reshape(2 * SEEDS, -1)
    big = np.nan_to_num(np.abs(q), nan=np.inf).max(axis=1)
    out = {
        "learner": cfg.to_dict(),
        "ring_slots": cfg.sparse_len,
        "learners": 2 * SEEDS,
        "native_kernel": native.load().name if native.load() else native.status(),
        "learners_differing_by_field": differ,
        "bit_identical": all(not v for v in differ.values()),
        "learners_q_above_1e6": int((big > 1e6).sum()),
        "learners_q_nonfinite": int((~np.isfinite(q)).any(axis=1).sum()),
    }
    print({k: v for k, v in out.items() if k != "learner"})
    write_json(Path(RESULTS) / "native_parity.json", out)


if __name__ == "__main__":
    main()
