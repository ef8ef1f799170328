"""The benchmark's Numba SARSA(λ) peer (experiments/_numba_peer.py) against the JAX learner:
with the same (hash) draws it must follow the same trajectories."""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from corridor import OBST, ROW, TARGET, corridor_mdp, sid

from jaxlrl.rl import (
    LearnerConfig,
    RewardConfig,
    Task,
    batch_layout,
    compile_task,
    epsilon_at,
    make_keys,
    run_batch,
    stack_tasks,
)

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "experiments"))
import _numba_peer as peer  # noqa: E402 (numba: the dev and bench extras)


@pytest.mark.parametrize(("trace", "q_init"), [("accumulating", 0.0), ("replacing", 2.0)])
def test_numba_peer_follows_the_jax_learner(trace, q_init):
    mdp = corridor_mdp()
    term = RewardConfig(variance_weight=3.0, target_reward=5.0, step_reward=-0.05)
    block = dataclasses.replace(term, obstacle_mode="block", obstacle_penalty=0.5)
    tasks = stack_tasks(
        [
            compile_task(mdp, Task("open", TARGET), term),
            compile_task(mdp, Task("end", TARGET, obstacles=(OBST,)), term),
            compile_task(mdp, Task("block", TARGET, obstacles=(OBST,)), block),
        ]
    )
    starts = np.full(3, sid(0, ROW))
    cfg = LearnerConfig(
        impl="sparse", rng="hash", trace=trace, episodes=20, max_steps=30, eval_every=10,
        lam=0.8, epsilon=0.5, epsilon_decay=0.9, epsilon_min=0.05, trace_len=12,
        q_init=q_init,
    )  # fmt: skip
    seeds = [0, 1, 2, 3]
    ref = run_batch(mdp, tasks, starts, seeds, cfg)
    tidx, sidx, _ = batch_layout(3, len(seeds))
    keys = np.asarray(jax.random.key_data(make_keys(seeds)))[sidx]
    eps = np.asarray(epsilon_at(cfg, jnp.arange(cfg.episodes + 1)), np.float32)
    for fn in (peer.sarsa_serial, peer.sarsa_parallel):
        for live in (False, True):
            q, steps, returns, success = fn(
                np.asarray(mdp.next_state), tasks, tidx, starts[tidx], keys, eps, cfg,
                live_only=live,
            )  # fmt: skip
            np.testing.assert_array_equal(steps, ref.steps)
            np.testing.assert_array_equal(success, ref.success)
            np.testing.assert_allclose(q, ref.q, rtol=0, atol=1e-5)
            np.testing.assert_allclose(returns, ref.returns, rtol=1e-5, atol=1e-5)
