"""Batched runs: vmap == separate runs, sharding, retrace guard, toy paths, checkpoints."""

from __future__ import annotations

import dataclasses
import os
import shutil
import subprocess
import sys
import textwrap

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from corridor import NX, NY, RCFG, ROW, TARGET, corridor_mdp, sid

from jaxlrl.errors import JaxlrlError
from jaxlrl.rl import (
    Box,
    LearnerConfig,
    Task,
    batch_layout,
    chain_hooks,
    compile_task,
    greedy_path,
    learner_step,
    load_policy,
    make_keys,
    make_run,
    progress_bar,
    restore_run_state,
    run_batch,
    run_checkpointer,
    save_policy,
    stack_tasks,
)
from jaxlrl.rl import batch as batch_mod

CFG = LearnerConfig(
    episodes=200, max_steps=60, alpha=0.3, lam=0.3, trace="replacing", epsilon=0.1, eval_every=10
)


@pytest.fixture(scope="module")
def setup():
    mdp = corridor_mdp()
    tasks = [
        Task("straight", TARGET),
        Task("blocked", TARGET, obstacles=(Box((2.5, ROW - 0.5, -1), (3.5, ROW + 0.5, 1)),)),
    ]
    arrays = stack_tasks([compile_task(mdp, t, RCFG) for t in tasks])
    starts = np.array([sid(0, ROW), sid(0, ROW)])
    return mdp, tasks, arrays, starts


@pytest.fixture(scope="module")
def batch(setup):
    mdp, tasks, arrays, starts = setup
    return run_batch(mdp, arrays, starts, [0, 1, 2], CFG)


def test_batch_layout_and_outputs(batch):
    B, E = 6, CFG.episodes
    assert batch.q.shape == (B, NX * NY, 8) and batch.steps.shape == (B, E)
    np.testing.assert_array_equal(batch.task_index, [0, 0, 0, 1, 1, 1])
    np.testing.assert_array_equal(batch.seed, [0, 1, 2, 0, 1, 2])
    assert np.all(batch.steps >= 1) and np.all(batch.steps <= CFG.max_steps)
    assert batch.path.shape == (B, CFG.max_steps + 1)
    assert np.all((batch.converged_episode >= CFG.eval_every) & (batch.converged_episode <= E))
    n = E // CFG.eval_every
    np.testing.assert_array_equal(batch.eval_episodes, CFG.eval_every * np.arange(1, n + 1))
    assert batch.greedy_returns.shape == (B, n) and batch.greedy_returns.dtype == np.float32
    assert np.all(np.isfinite(batch.greedy_returns))
    conv = batch.converged_return_episode
    assert conv.shape == (B,) and np.all((conv >= CFG.eval_every) & (conv <= E))


def test_vmap_equals_separate_runs(setup, batch):
    mdp, tasks, arrays, starts = setup
    for t in range(2):
        one_task = stack_tasks([type(arrays)(*(np.asarray(f)[t] for f in arrays))])
        for k, seed in enumerate([0, 1, 2]):
            single = run_batch(mdp, one_task, starts[t : t + 1], [seed], CFG)
            b = t * 3 + k
            np.testing.assert_array_equal(single.q[0], batch.q[b])
            np.testing.assert_array_equal(single.steps[0], batch.steps[b])
            np.testing.assert_array_equal(single.returns[0], batch.returns[b])
            np.testing.assert_array_equal(single.path[0], batch.path[b])
            assert single.converged_episode[0] == batch.converged_episode[b]
            np.testing.assert_array_equal(single.greedy_returns[0], batch.greedy_returns[b])
            assert single.converged_return_episode[0] == batch.converged_return_episode[b]


def test_no_retrace(setup, batch, monkeypatch):
    """Same shapes and config: run_batch reuses jit's compiled block (learner_step, which
    the block traces, is never traced again); a new config does trace."""
    mdp, tasks, arrays, starts = setup
    chex.clear_trace_counter()
    monkeypatch.setattr(batch_mod, "learner_step", chex.assert_max_traces(learner_step, n=0))
    again = run_batch(mdp, arrays, starts[::-1].copy(), [5, 6, 7], CFG)
    assert not np.array_equal(again.q, batch.q)
    with pytest.raises(AssertionError, match="traced > 0 times"):  # the guard does fire
        run_batch(mdp, arrays, starts, [5, 6, 7], dataclasses.replace(CFG, episodes=20))
    chex.clear_trace_counter()


def test_make_run_is_pure_and_jits_once(setup):
    """make_run's functions under one jit: traced once for two batches of one shape, and
    a block of episodes equals run_batch's learners."""
    mdp, tasks, arrays, starts = setup
    cfg = LearnerConfig(episodes=5, max_steps=40, eval_every=5, impl="sparse")
    fns = make_run(cfg, *np.shape(mdp.next_state))
    tidx, sidx, _ = batch_layout(2, 3)
    dt = cfg.jnp_dtype
    task_j = type(arrays)(
        *(jnp.asarray(f, dt if f.dtype.kind == "f" else f.dtype) for f in map(np.asarray, arrays))
    )
    mdp_j = mdp._replace(next_state=jnp.asarray(mdp.next_state, jnp.int32))
    block = jax.jit(chex.assert_max_traces(fns.run_block, n=1))
    outs = []
    for seeds in ([0, 1, 2], [7, 8, 9]):
        keys = make_keys(seeds)[sidx]
        st = jnp.asarray(starts[tidx], jnp.int32)
        state = fns.init(keys, st)
        outs.append(
            block(
                state.learner,
                keys,
                jnp.asarray(tidx),
                st,
                (mdp_j, task_j),
                jnp.int32(5),
                jnp.int32(0),
            )
        )
    ref = run_batch(mdp, arrays, starts, [7, 8, 9], cfg, compact_min=None)
    np.testing.assert_array_equal(np.asarray(outs[1].q), ref.q)
    np.testing.assert_array_equal(np.asarray(outs[1].steps), ref.steps)


def test_greedy_path_is_shortest_safe_path(setup, batch):
    mdp, tasks, arrays, starts = setup
    straight = [sid(ix, ROW) for ix in range(NX)]
    for b in range(3):  # no obstacle: the corridor itself
        assert batch.success[b]
        np.testing.assert_array_equal(batch.path[b, : batch.path_len[b]], straight)
    obstacle = sid(3, ROW)
    assert arrays.obstacle[1, obstacle] and arrays.terminal[1, obstacle]
    best, best_ret = None, -np.inf
    for b in range(3, 6):  # obstacle on the corridor: every learner goes round it
        path = batch.path[b, : batch.path_len[b]]
        assert batch.success[b] and obstacle not in path
        ret = arrays.reward[1, path[1:]].sum()
        if ret > best_ret:
            best, best_ret = path, ret
    # the best learner (as the planner picks it) takes the optimal one-state detour
    off = [s for s in best if s % NY != ROW]
    assert len(best) == NX and len(off) == 1 and off[0] // NY == 3


def test_greedy_path_public(setup, batch):
    mdp, tasks, arrays, starts = setup
    one = type(arrays)(*(np.asarray(f)[0] for f in arrays))
    path, length, success = greedy_path(mdp, one, batch.q[0], int(starts[0]), CFG.max_steps + 1)
    np.testing.assert_array_equal(np.asarray(path), batch.path[0])
    assert int(length) == batch.path_len[0] and bool(success)


def test_learner_independent_of_batch_composition(setup):
    """A learner's result does not depend on who shares its batch (the cheap hash RNG;
    threefry is covered by ``test_vmap_equals_separate_runs``)."""
    mdp, tasks, arrays, starts = setup
    for rng in ("hash",):
        cfg = LearnerConfig(episodes=10, max_steps=40, eval_every=5, impl="sparse", rng=rng)
        big = run_batch(mdp, arrays, starts, [11, 12, 13, 14], cfg)
        small = run_batch(mdp, arrays, starts, [13], cfg)
        np.testing.assert_array_equal(big.q[[2, 6]], small.q)
        np.testing.assert_array_equal(big.steps[[2, 6]], small.steps)


@pytest.mark.parametrize("impl", ["sparse", "dense"])
def test_compaction_is_bit_identical(setup, impl):
    """Moving unfinished learners into smaller lockstep batches changes nothing: 16
    learners compacted down to batches of 2 equal one uncompacted batch, field by field
    (the lockstep XLA loop: the native kernel has no masked steps to compact away)."""
    mdp, tasks, arrays, starts = setup
    cfg = LearnerConfig(
        episodes=12, max_steps=40, eval_every=4, impl=impl, rng="hash", epsilon=0.3, kernel="xla"
    )
    seeds = list(range(8))
    plain = run_batch(mdp, arrays, starts, seeds, cfg, compact_min=None)
    events = []
    packed = run_batch(mdp, arrays, starts, seeds, cfg, compact_min=2, on_block=events.append)
    assert any(len(e.batch_sizes) > 1 for e in events)  # it did compact
    assert np.ptp(plain.steps.reshape(16, 3, 4).sum(-1), axis=0).max() > 0  # uneven blocks
    for name in plain._fields:
        np.testing.assert_array_equal(getattr(packed, name), getattr(plain, name), err_msg=name)


def test_resume_equals_uninterrupted(setup, tmp_path):
    mdp, tasks, arrays, starts = setup
    cfg = LearnerConfig(episodes=30, max_steps=40, eval_every=5, impl="sparse")
    full = run_batch(mdp, arrays, starts, [3, 4], cfg)
    ck = tmp_path / "run"
    assert restore_run_state(ck, cfg, mdp, arrays, starts, [3, 4]) is None  # nothing yet
    save = run_checkpointer(ck, cfg, arrays, starts, [3, 4], tasks, every=10)
    run_batch(mdp, arrays, starts, [3, 4], cfg, on_block=save)
    # simulate a run killed after its first checkpoint: drop the later steps
    for step in (20, 30):
        shutil.rmtree(ck / str(step))
    initial = restore_run_state(ck, cfg, mdp, arrays, starts, [3, 4])
    assert initial is not None and initial[1] == 10
    resumed = run_batch(mdp, arrays, starts, [3, 4], cfg, initial=initial, on_block=save)
    for name in ("q", "steps", "returns", "path", "converged_episode", "success"):
        np.testing.assert_array_equal(getattr(resumed, name), getattr(full, name), err_msg=name)
    for name in full._fields:  # every field, the greedy-return history included
        np.testing.assert_array_equal(getattr(resumed, name), getattr(full, name), err_msg=name)
    # a checkpoint of another run is refused, naming what differs
    with pytest.raises(JaxlrlError, match="key_data"):
        restore_run_state(ck, cfg, mdp, arrays, starts, [3, 5])
    with pytest.raises(JaxlrlError, match="initial"):  # a state of another batch size
        run_batch(mdp, arrays, starts, [3, 4, 5], cfg, initial=initial)
    with pytest.raises(JaxlrlError, match="multiple of eval_every"):
        run_checkpointer(ck, cfg, arrays, starts, [3, 4], every=7)


def test_hooks_see_every_block(setup):
    mdp, tasks, arrays, starts = setup
    cfg = LearnerConfig(episodes=12, max_steps=40, eval_every=5)
    events = []
    run_batch(
        mdp,
        arrays,
        starts,
        [0],
        cfg,
        on_block=chain_hooks(progress_bar(disable=True), None, events.append),
    )
    assert [(e.episodes_before, e.episodes_done) for e in events] == [(0, 5), (5, 10), (10, 12)]
    assert all(e.episodes_total == 12 and e.num_learners == 2 for e in events)
    assert events[-1].state.path.shape[0] >= 2


def test_policy_roundtrip(setup, batch, tmp_path):
    mdp, tasks, arrays, starts = setup
    save_policy(tmp_path / "pol", batch, CFG, specs=tasks, extra={"note": "x"})
    res, cfg, meta = load_policy(tmp_path / "pol")
    assert cfg == CFG and meta["specs"][1]["name"] == "blocked" and meta["extra"]["note"] == "x"
    for name in batch._fields:
        np.testing.assert_array_equal(getattr(res, name), getattr(batch, name), err_msg=name)


SHARD_SCRIPT = textwrap.dedent("""
    import jax, numpy as np
    jax.config.update("jax_enable_x64", True)
    assert jax.device_count() == 4, jax.devices()
    import sys; sys.path.insert(0, {tests!r})
    from corridor import corridor_mdp, TARGET, RCFG, sid, ROW
    from jaxlrl.rl import LearnerConfig, Task, Box, compile_task, run_batch, stack_tasks
    mdp = corridor_mdp()
    arrays = stack_tasks([compile_task(mdp, Task("a", TARGET), RCFG)])
    for kernel in ("xla", "native"):  # the lockstep loop and the FFI kernel, each device's own
        cfg = LearnerConfig(episodes=10, max_steps=40, eval_every=5, impl="sparse", kernel=kernel)
        seeds = [0, 1, 2, 3, 4, 5]   # 6 learners over 4 devices: exercises padding
        sharded = run_batch(mdp, arrays, [sid(0, ROW)], seeds, cfg)
        single = run_batch(mdp, arrays, [sid(0, ROW)], seeds, cfg, shard=False)
        for name in sharded._fields:
            np.testing.assert_array_equal(getattr(sharded, name), getattr(single, name), name)
        # sharded AND compacted (32 learners on 4 devices, batches down to 4) == single device
        seeds = list(range(32))
        packed = run_batch(mdp, arrays, [sid(0, ROW)], seeds, cfg, compact_min=4)
        single = run_batch(mdp, arrays, [sid(0, ROW)], seeds, cfg, shard=False, compact_min=None)
        for name in packed._fields:
            np.testing.assert_array_equal(getattr(packed, name), getattr(single, name), name)
    print("SHARD_OK")
""")


def test_sharded_equals_unsharded(tmp_path):
    script = tmp_path / "shard.py"
    script.write_text(SHARD_SCRIPT.format(tests=os.path.dirname(__file__)))
    env = dict(
        os.environ,
        XLA_FLAGS="--xla_force_host_platform_device_count=4 --xla_cpu_multi_thread_eigen=false",
        JAX_PLATFORMS="cpu",
    )
    out = subprocess.run(
        [sys.executable, str(script)], env=env, capture_output=True, text=True, timeout=300
    )
    assert out.returncode == 0 and "SHARD_OK" in out.stdout, out.stderr[-3000:]
