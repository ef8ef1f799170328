"""The native learner kernel (jaxlrl/rl/native.py) against the pure-JAX reference step."""

from __future__ import annotations

import dataclasses
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from corridor import OBST, ROW, TARGET, corridor_mdp, sid

from jaxlrl.errors import JaxlrlError
from jaxlrl.rl import (
    LearnerConfig,
    RewardConfig,
    Task,
    batch_layout,
    compile_task,
    learner_step,
    make_keys,
    make_run,
    native,
    resolve_kernel,
    run_batch,
    stack_tasks,
)
from jaxlrl.rl import batch as batch_mod

NATIVE_OFF = os.environ.get(native.DISABLE_ENV, "1").strip().lower() in ("0", "false", "no", "off")
needs_native = pytest.mark.skipif(NATIVE_OFF, reason="native kernel disabled")


@pytest.fixture(scope="module")
def setup():  # the native tests fail (not skip) where the kernel should build but does not
    """Three tasks: open corridor, an obstacle that ends the episode, one that blocks moves."""
    if native.load() is None:
        pytest.fail(f"the native kernel must build here: {native.status()}")
    mdp = corridor_mdp()
    term = RewardConfig(variance_weight=3.0, target_reward=5.0, step_reward=-0.05)
    block = dataclasses.replace(term, obstacle_mode="block", obstacle_penalty=0.5)
    arrays = stack_tasks(
        [
            compile_task(mdp, Task("open", TARGET), term),
            compile_task(mdp, Task("end", TARGET, obstacles=(OBST,)), term),
            compile_task(mdp, Task("block", TARGET, obstacles=(OBST,)), block),
        ]
    )
    assert np.asarray(arrays.blocked).any()
    return mdp, arrays, np.full(3, sid(0, ROW))


def _both(setup, cfg, seeds, **kw):
    mdp, arrays, starts = setup
    ref = run_batch(mdp, arrays, starts, seeds, dataclasses.replace(cfg, kernel="xla"), **kw)
    nat = run_batch(mdp, arrays, starts, seeds, dataclasses.replace(cfg, kernel="native"), **kw)
    return ref, nat


@needs_native
@pytest.mark.parametrize("rng", ["threefry", "hash"])
@pytest.mark.parametrize("trace", ["accumulating", "replacing"])
def test_native_equals_reference_bit_for_bit(setup, rng, trace):
    """Every output field equal, bit for bit: Q-tables, curves, paths, convergence; with a
    decaying ε, episodes cut by the step limit, ring wrap-around (K < episode length)."""
    cfg = LearnerConfig(
        impl="sparse",
        rng=rng,
        trace=trace,
        episodes=24,
        max_steps=30,
        eval_every=7,
        alpha=0.4,
        gamma=0.9,
        lam=0.8,
        epsilon=0.5,
        epsilon_decay=0.9,
        epsilon_min=0.05,
        trace_len=12,
    )
    assert cfg.sparse_len < cfg.max_steps  # the ring wraps
    ref, nat = _both(setup, cfg, [0, 1, 2, 3])
    assert (ref.steps == cfg.max_steps).any() and (ref.steps < cfg.sparse_len).any()
    for name in ref._fields:
        np.testing.assert_array_equal(getattr(nat, name), getattr(ref, name), err_msg=name)


@needs_native
def test_native_equals_reference_optimistic(setup):
    """Optimistic initial values (``q_init``), the planner's kind of setting."""
    cfg = LearnerConfig(
        impl="sparse", episodes=12, max_steps=40, eval_every=4, q_init=3.0, lam=0.5, gamma=0.99
    )
    ref, nat = _both(setup, cfg, [2, 3])
    for name in ref._fields:
        np.testing.assert_array_equal(getattr(nat, name), getattr(ref, name), err_msg=name)


@needs_native
def test_native_equals_reference_diverging(setup):
    """Accumulating traces that diverge (α = 1, γλ = .99, a huge optimistic start: the
    TD errors are ~1e34 and α times a pair's summed trace passes 2) overflow Q to inf and
    then NaN while the ring evicts pairs (K < episode length): the kernel still equals the
    reference, NaN for NaN."""
    cfg = LearnerConfig(
        impl="sparse",
        episodes=8,
        max_steps=60,
        eval_every=4,
        alpha=1.0,
        gamma=0.99,
        lam=1.0,
        epsilon=0.3,
        q_init=1e36,
        trace_len=20,
    )
    ref, nat = _both(setup, cfg, [0, 1, 2, 3])
    assert np.isnan(np.asarray(ref.q)).any()
    for name in ref._fields:
        np.testing.assert_array_equal(getattr(nat, name), getattr(ref, name), err_msg=name)


@needs_native
def test_native_equals_reference_non_finite_q(setup):
    """A block started from Q-tables holding NaN and ±inf beside finite values, with stale
    pairs in the rings: argmax ranks NaN first (XLA's argmax, in ε-greedy's cyclic order and
    on the greedy path), and a non-finite step reaches the pairs of every ring slot (XLA's
    scatter adds ``step * 0 = NaN`` to the slots of earlier episodes too)."""
    mdp, arrays, starts = setup
    cfg = LearnerConfig(impl="sparse", episodes=6, max_steps=30, trace_len=8, kernel="xla")
    ncfg = dataclasses.replace(cfg, kernel="native")
    env = batch_mod.device_env(mdp, arrays, cfg)
    tidx, sidx, _ = batch_layout(3, 2)
    keys = make_keys([4, 5])[sidx]
    st, ti = jnp.asarray(starts[tidx], jnp.int32), jnp.asarray(tidx)
    fns = make_run(cfg, *np.shape(mdp.next_state))
    state = jax.jit(lambda k: fns.run_block(fns.init(k, st).learner, k, ti, st, env, 2, 0))(keys)
    assert (np.asarray(state.trace.s) != 0).any()  # the rings hold the pairs of episode 2
    rng = np.random.default_rng(0)
    q = rng.normal(size=state.q.shape).astype(np.float32)
    pick = rng.random(q.shape)
    q[pick < 0.03] = np.nan
    q[(pick >= 0.03) & (pick < 0.05)] = np.inf
    q[(pick >= 0.05) & (pick < 0.07)] = -np.inf
    state = state._replace(q=jnp.asarray(q))
    ref = jax.jit(lambda ls: fns.run_block(ls, keys, ti, st, env, jnp.int32(6), jnp.int32(0)))(
        state
    )
    nat = make_run(ncfg, *np.shape(mdp.next_state)).run_block(
        state, keys, ti, st, env, jnp.int32(6), jnp.int32(0)
    )
    assert np.isnan(np.asarray(ref.q)).sum() > np.isnan(q).sum()
    for a, b in zip(jax.tree_util.tree_leaves(ref), jax.tree_util.tree_leaves(nat)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    path = jax.jit(
        jax.vmap(
            lambda qq, t, s0: batch_mod.greedy_step_path(env[0], _task(env, t), qq, s0, 31, 0.9)
        )
    )
    p_ref = path(ref.q, ti, st)
    p_nat = native.greedy(ref.q, ti, st, env, 31, 0.9)
    np.testing.assert_array_equal(np.asarray(p_nat[0]), np.asarray(p_ref[0]))
    np.testing.assert_array_equal(np.asarray(p_nat[1]), np.asarray(p_ref[3]))


@needs_native
def test_native_equals_reference_float64(setup):
    cfg = LearnerConfig(impl="sparse", episodes=10, max_steps=40, eval_every=5, dtype="float64")
    ref, nat = _both(setup, cfg, [5, 6])
    assert nat.q.dtype == np.float64
    for name in ref._fields:
        np.testing.assert_array_equal(getattr(nat, name), getattr(ref, name), err_msg=name)


@needs_native
def test_native_block_independent_of_threads_and_batch(setup):
    """The kernel's thread count and a learner's batch mates change nothing."""
    mdp, arrays, starts = setup
    cfg = resolve_kernel(LearnerConfig(impl="sparse", episodes=6, max_steps=40, rng="hash"))
    assert cfg.kernel == "native"
    env = batch_mod.device_env(mdp, arrays, cfg)
    tidx, sidx, _ = batch_layout(3, 4)
    keys = make_keys([9, 8, 7, 6])[sidx]
    st = jnp.asarray(starts[tidx], jnp.int32)
    fns = make_run(cfg, *np.shape(mdp.next_state))
    state = fns.init(keys, st).learner
    outs = [
        jax.jit(
            lambda ls, k, ti, s, th=th: native.sarsa_block(
                cfg, ls, k, ti, s, env, jnp.int32(6), threads=th
            )
        )(state, keys, jnp.asarray(tidx), st)
        for th in (1, 3)
    ]
    rows = np.array([1, 6, 11])
    one = jax.tree_util.tree_map(lambda x: x[rows], state)
    alone = native.sarsa_block(
        cfg, one, keys[rows], jnp.asarray(tidx[rows]), st[rows], env, jnp.int32(6), threads=1
    )
    for a, b, c in zip(*(jax.tree_util.tree_leaves(x) for x in (*outs, alone))):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
        np.testing.assert_array_equal(np.asarray(a)[rows], np.asarray(c))


@needs_native
def test_native_resumes_mid_block_state(setup):
    """A block started from a state the XLA loop left mid-episode (partly filled ring)
    ends where the XLA loop ends."""
    mdp, arrays, starts = setup
    cfg = LearnerConfig(impl="sparse", episodes=8, max_steps=40, lam=0.9, kernel="xla")
    ncfg = dataclasses.replace(cfg, kernel="native")
    env = batch_mod.device_env(mdp, arrays, cfg)
    tidx, sidx, _ = batch_layout(3, 2)
    keys = make_keys([1, 2])[sidx]
    st, ti = jnp.asarray(starts[tidx], jnp.int32), jnp.asarray(tidx)
    fns = make_run(cfg, *np.shape(mdp.next_state))
    state = fns.init(keys, st).learner
    # 37 lockstep steps of the reference: learners are mid-episode, rings partly filled

    def one(ls, k, t, s):
        return learner_step(cfg, ls, k, env[0], _task(env, t), s, jnp.int32(8))

    mid = jax.jit(
        lambda ls: jax.lax.fori_loop(0, 37, lambda i, x: jax.vmap(one)(x, keys, ti, st), ls)
    )(state)
    assert (np.asarray(mid.t) > 0).any()
    ref = jax.jit(lambda ls: fns.run_block(ls, keys, ti, st, env, jnp.int32(8), jnp.int32(0)))(mid)
    nat = make_run(ncfg, *np.shape(mdp.next_state)).run_block(
        mid, keys, ti, st, env, jnp.int32(8), jnp.int32(0)
    )
    for a, b in zip(jax.tree_util.tree_leaves(ref), jax.tree_util.tree_leaves(nat)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def _task(env, t):
    return type(env[1])(*(f[t] for f in env[1]))


def test_resolve_kernel():
    expect = "xla" if NATIVE_OFF else "native"
    assert resolve_kernel(LearnerConfig(impl="sparse")).kernel == expect
    assert resolve_kernel(LearnerConfig(impl="dense")).kernel == "xla"
    assert resolve_kernel(LearnerConfig(impl="sparse", algorithm="watkins_q")).kernel == "xla"
    assert resolve_kernel(LearnerConfig(impl="sparse", kernel="xla")).kernel == "xla"
    with pytest.raises(JaxlrlError, match="kernel"):
        resolve_kernel(LearnerConfig(impl="dense", kernel="native"))
    with pytest.raises(JaxlrlError, match="kernel"):
        LearnerConfig(kernel="fast")


@needs_native
def test_native_run_block_under_vmap(setup):
    """``vmap`` over an extra leading axis (two replicas with different keys) equals each
    replica alone."""
    mdp, arrays, starts = setup
    cfg = resolve_kernel(LearnerConfig(impl="sparse", episodes=4, max_steps=30))
    env = batch_mod.device_env(mdp, arrays, cfg)
    tidx, sidx, _ = batch_layout(3, 2)
    st, ti = jnp.asarray(starts[tidx], jnp.int32), jnp.asarray(tidx)
    fns = make_run(cfg, *np.shape(mdp.next_state))
    keys = jnp.stack([make_keys([1, 2])[sidx], make_keys([3, 4])[sidx]])
    states = jax.vmap(lambda k: fns.init(k, st).learner)(keys)

    def block(ls, k):
        return fns.run_block(ls, k, ti, st, env, jnp.int32(4), jnp.int32(0))

    both = jax.jit(jax.vmap(block))(states, keys)
    for r in range(2):
        one = block(jax.tree_util.tree_map(lambda x, r=r: x[r], states), keys[r])
        for a, b in zip(jax.tree_util.tree_leaves(both), jax.tree_util.tree_leaves(one)):
            np.testing.assert_array_equal(np.asarray(a)[r], np.asarray(b))
