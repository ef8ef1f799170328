"""Value iteration (the exact optimum) against brute-force enumeration of action sequences."""

import itertools

import chex
import jax
import numpy as np
import pytest

from jaxlrl import rl
from jaxlrl.rl import dp

GAMMA = 0.9


def _toy(seed: int, shape=(4, 3), *, planning=False):
    """A small grid MDP and three tasks with random rewards, blocked states and penalties.

    ``planning``: rewards like the planner's (≤ 0 everywhere, +10 on entering a terminal
    target), so the optimum ends at the target instead of looping forever.
    """
    rng = np.random.default_rng(seed)
    S = shape[0] * shape[1]
    mdp = rl.make_grid_mdp(shape, rng.uniform(0, 1, S), rng.normal(size=(S, 3)))
    tasks = []
    for _ in range(3):
        terminal = np.zeros(S, bool)
        terminal[rng.choice(S, 2, replace=False)] = True
        blocked = np.zeros(S, bool)
        blocked[rng.choice(np.flatnonzero(~terminal), 2, replace=False)] = True
        penalty = -rng.uniform(0, 3, S) * blocked
        reward = -rng.uniform(0, 1, S) + 10.0 * terminal if planning else rng.normal(size=S)
        tasks.append(rl.make_task_arrays(reward, terminal, blocked=blocked, penalty=penalty))
    return mdp, tasks


def _brute_force(mdp, task, s0: int, horizon: int, gamma: float) -> float:
    """Best discounted return over all 8^H action sequences (the learner's env semantics)."""
    ns = np.asarray(mdp.next_state)
    best = -np.inf
    for seq in itertools.product(range(ns.shape[1]), repeat=horizon):
        s, total = s0, 0.0
        for t, a in enumerate(seq):
            s2 = ns[s, a]
            if task.blocked[s2]:
                r, s2 = task.reward[s] + task.penalty[s2], s
            else:
                r = task.reward[s2]
            total += gamma**t * r
            s = s2
            if task.terminal[s2]:
                break
        best = max(best, total)
    return best


@pytest.mark.parametrize("seed", [0, 1])
def test_finite_horizon_values_equal_brute_force(seed):
    mdp, tasks = _toy(seed)
    horizon = 4
    res = dp.value_iteration(mdp, rl.stack_tasks(tasks), GAMMA, tol=0.0, max_iters=horizon)
    assert np.all(np.asarray(res.iters) == horizon)
    for t, task in enumerate(tasks):
        for s0 in range(mdp.num_states):
            if task.terminal[s0]:
                continue
            want = _brute_force(mdp, task, s0, horizon, GAMMA)
            np.testing.assert_allclose(float(res.v[t, s0]), want, rtol=1e-12, atol=1e-12)


def test_fixed_point_and_batched_equals_one_task_at_a_time():
    mdp, tasks = _toy(2)
    res = dp.value_iteration(mdp, rl.stack_tasks(tasks), GAMMA, tol=1e-12)
    assert np.all(np.asarray(res.residual) <= 1e-12)
    for t, task in enumerate(tasks):
        one = dp.value_iteration(mdp, rl.stack_tasks([task]), GAMMA, tol=1e-12)
        np.testing.assert_array_equal(np.asarray(one.q[0]), np.asarray(res.q[t]))
        # Bellman optimality holds at the fixed point, written out in NumPy
        ns = np.asarray(mdp.next_state)
        s = np.arange(mdp.num_states)[:, None]
        blk = task.blocked[ns]
        r = np.where(blk, task.reward[s] + task.penalty[ns], task.reward[ns])
        s2 = np.where(blk, s, ns)
        v = np.asarray(res.v[t])
        q = r + np.where(task.terminal[s2], 0.0, GAMMA * v[s2])
        np.testing.assert_allclose(q, np.asarray(res.q[t]), atol=1e-10)


def test_greedy_path_under_q_star_achieves_the_optimal_return():
    mdp, tasks = _toy(3, shape=(6, 5), planning=True)
    res = dp.value_iteration(mdp, rl.stack_tasks(tasks), GAMMA)
    starts = [int(np.flatnonzero(~t.terminal & ~t.blocked)[0]) for t in tasks]
    opt = dp.optimal_return(res, starts)
    for t, task in enumerate(tasks):
        path, length, success = rl.greedy_path(mdp, task, res.q[t], starts[t], 60)
        assert bool(success)
        path = np.asarray(path)[: int(length)]
        ns = np.asarray(mdp.next_state)
        total, s = 0.0, path[0]
        for k, s_next in enumerate(path[1:]):
            a = int(np.argmax(np.asarray(res.q[t, s])))
            blocked_move = task.blocked[ns[s, a]]
            r = task.reward[s] + task.penalty[ns[s, a]] if blocked_move else task.reward[s_next]
            total += GAMMA**k * r
            s = s_next
        np.testing.assert_allclose(total, opt[t], rtol=1e-12)


COMPILE_EVENT = "/jax/core/compile/backend_compile_duration"


def test_value_iteration_runs_under_jit_once(monkeypatch):
    """One compilation for every call of one shape (gamma, tol and max_iters are traced);
    the counter and the trace guard both fire for a new shape (positive control)."""
    mdp, tasks = _toy(4)
    stacked = rl.stack_tasks(tasks)
    dp.solve_batch.clear_cache()  # another test may have compiled this shape already
    chex.clear_trace_counter()
    monkeypatch.setattr(dp, "solve_one", chex.assert_max_traces(dp.solve_one, n=1))
    compiles = []

    def listen(event, duration, **kwargs):
        if event == COMPILE_EVENT:
            compiles.append(event)

    jax.monitoring.register_event_duration_secs_listener(listen)
    try:
        a = dp.value_iteration(mdp, stacked, GAMMA)
        b = dp.value_iteration(mdp, stacked, 0.5, tol=1e-6, max_iters=50)
        assert len(compiles) == 1, compiles
        assert not np.allclose(np.asarray(a.q), np.asarray(b.q))  # the new gamma took effect
        with pytest.raises(AssertionError, match="traced > 1 times"):  # the guard does fire
            dp.value_iteration(mdp, rl.stack_tasks(tasks[:2]), GAMMA)
    finally:
        jax.monitoring.unregister_event_duration_listener(listen)
        dp.solve_batch.clear_cache()
        chex.clear_trace_counter()
    assert np.all(np.isfinite(np.asarray(a.q))) and np.all(np.isfinite(np.asarray(b.q)))
    assert jax.numpy.result_type(a.q) == jax.numpy.result_type(float)


def test_compile_counter_counts_a_new_shape():
    """Positive control for the counter itself: a new task count compiles once more."""
    mdp, tasks = _toy(5)
    compiles = []

    def listen(event, duration, **kwargs):
        if event == COMPILE_EVENT:
            compiles.append(event)

    dp.solve_batch.clear_cache()
    jax.monitoring.register_event_duration_secs_listener(listen)
    try:
        dp.value_iteration(mdp, rl.stack_tasks(tasks), GAMMA)
        dp.value_iteration(mdp, rl.stack_tasks(tasks), 0.7)
        dp.value_iteration(mdp, rl.stack_tasks(tasks[:1]), GAMMA)
    finally:
        jax.monitoring.unregister_event_duration_listener(listen)
    assert len(compiles) == 2
