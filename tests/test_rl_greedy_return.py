"""Greedy-path returns: hand-computed histories, a NumPy replay of the recorded paths, and
:func:`return_convergence` on hand-made histories."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest

from jaxlrl import rl
from jaxlrl.errors import JaxlrlError

RIGHT = rl.ACTIONS.index((1, 0))


def _corridor_tasks():
    """A 4 × 1 corridor, rewards ``[0, -1, -2, 10]``, target 3; task 1 blocks state 2."""
    reward = np.array([0.0, -1.0, -2.0, 10.0])
    terminal = np.array([False, False, False, True])
    free = rl.make_task_arrays(reward, terminal)
    walled = rl.make_task_arrays(
        reward,
        terminal,
        blocked=np.array([False, False, True, False]),
        penalty=np.array([0.0, 0.0, -3.0, 0.0]),
    )
    mdp = rl.make_grid_mdp((4, 1), np.ones(4), np.zeros((4, 3)))
    return mdp, rl.stack_tasks([free, walled])


@pytest.mark.parametrize("dtype", ["float64", "float32"])
def test_evaluate_records_hand_computed_returns(dtype):
    """Always moving right with γ = 0.5 and paths of 5 states:

    * free corridor: 0 → 1 → 2 → 3 (terminal), G = -1 + 0.5·(-2) + 0.25·10 = 0.5;
    * state 2 blocked: 0 → 1, then three refused moves paying reward[1] + penalty[2] = -4:
      G = -1 - 4·(0.5 + 0.25 + 0.125) = -4.5.

    Written to slot 1 (episode 2 of eval_every = 1); the other slots stay NaN."""
    mdp, tasks = _corridor_tasks()
    cfg = rl.LearnerConfig(gamma=0.5, episodes=3, eval_every=1, max_steps=4, dtype=dtype)
    fns = rl.make_run(cfg, 4, len(rl.ACTIONS))
    tidx, starts = jnp.array([0, 1], jnp.int32), jnp.zeros(2, jnp.int32)
    state = fns.init(rl.make_keys([0, 1]), starts)
    assert state.greedy_return.shape == (2, 3) and state.greedy_return.dtype == cfg.jnp_dtype
    q = jnp.zeros_like(state.learner.q).at[:, :, RIGHT].set(1.0)
    state = state._replace(learner=state.learner._replace(q=q))
    dt = cfg.jnp_dtype
    env = (
        mdp._replace(next_state=jnp.asarray(mdp.next_state, jnp.int32)),
        rl.TaskArrays(*(jnp.asarray(f, dt if f.dtype.kind == "f" else f.dtype) for f in tasks)),
    )
    out = fns.evaluate(state, tidx, starts, env, jnp.int32(2))
    np.testing.assert_array_equal(np.asarray(out.path), [[0, 1, 2, 3, -1], [0, 1, 1, 1, 1]])
    hist = np.asarray(out.greedy_return)
    assert hist.dtype == np.dtype(dtype)
    np.testing.assert_array_equal(hist[:, 1], [0.5, -4.5])  # exact in binary
    assert np.isnan(hist[:, [0, 2]]).all()


def _replay(mdp, task, q, path, gamma):
    """NumPy env_step along the greedy path: checks the path; ``(return, refused moves)``."""
    nxt = np.asarray(mdp.next_state)
    reward, terminal = np.asarray(task.reward), np.asarray(task.terminal)
    blocked, penalty = np.asarray(task.blocked), np.asarray(task.penalty)
    s, ret, disc, refused = int(path[0]), 0.0, 1.0, 0
    for t in range(1, len(path)):
        if path[t] < 0:
            break
        s2 = int(nxt[s, np.argmax(q[s])])
        if blocked[s2]:
            r, s2, refused = reward[s] + penalty[s2], s, refused + 1
        else:
            r = reward[s2]
        assert s2 == path[t]
        ret += disc * r
        disc *= gamma
        s = s2
        if terminal[s]:
            assert t + 1 == len(path) or path[t + 1] == -1
            break
    return ret, refused


@pytest.mark.parametrize("mode", ["terminate", "block"])
def test_history_equals_numpy_replay_of_greedy_paths(mode):
    """Every evaluation's recorded return equals a NumPy replay of the greedy path that the
    ``on_block`` hook saw at that evaluation (with the learner's Q-table; refused moves are
    covered by the hand-computed test above)."""
    nx, ny, row = 6, 3, 1
    ix, iy = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")
    var = np.where(iy == row, 0.01, 0.5).reshape(-1)
    eff = np.stack([ix, iy, 0 * ix], -1).reshape(-1, 3).astype(float)
    mdp = rl.make_grid_mdp((nx, ny), var, eff)
    target = rl.Box((nx - 1.5, row - 0.5, -1), (nx - 0.5, row + 0.5, 1))
    wall = rl.Box((2.5, row - 0.5, -1), (3.5, row + 0.5, 1))
    rcfg = rl.RewardConfig(variance_weight=2.0, step_reward=-0.1, obstacle_mode=mode)
    tasks = rl.stack_tasks(
        [
            rl.compile_task(mdp, rl.Task(n, target, obstacles=o), rcfg)
            for n, o in (("free", ()), ("wall", (wall,)))
        ]
    )
    starts = np.array([row, row])
    cfg = rl.LearnerConfig(
        episodes=23, eval_every=5, max_steps=30, gamma=0.8, epsilon=0.3, dtype="float64"
    )
    events = []
    res = rl.run_batch(mdp, tasks, starts, [0, 1], cfg, on_block=events.append)
    np.testing.assert_array_equal(res.eval_episodes, [5, 10, 15, 20, 23])
    assert [e.episodes_done for e in events] == list(res.eval_episodes)
    B = 4
    for k, ev in enumerate(events):
        q, paths = np.asarray(ev.state.learner.q), np.asarray(ev.state.path)
        for b in range(B):
            task = rl.TaskArrays(*(np.asarray(f)[res.task_index[b]] for f in tasks))
            want, _ = _replay(mdp, task, q[b], paths[b], cfg.gamma)
            np.testing.assert_allclose(res.greedy_returns[b, k], want, rtol=1e-12, atol=1e-12)
        np.testing.assert_array_equal(
            np.asarray(ev.state.greedy_return)[:B, : k + 1], res.greedy_returns[:, : k + 1]
        )
    np.testing.assert_array_equal(
        res.converged_return_episode,
        rl.return_convergence(res.greedy_returns, res.eval_episodes),
    )


EPS = np.array([10, 20, 30, 40, 50])


@pytest.mark.parametrize(
    ("history", "want"),
    [
        ([1.0, 5.0, 9.95, 10.05, 10.0], 30),  # within ±0.1 of 10 from the third on
        ([10.0, 10.0, 3.0, 10.0, 10.0], 40),  # a later excursion resets it
        ([10.0, 10.0, 10.0, 10.0, 10.0], 10),  # settled from the start
        ([10.0, 10.0, 10.0, 10.0, 11.0], 50),  # only the final value itself
        ([-20.0, -10.2, -9.95, -10.05, -10.0], 30),  # negative returns: 1 % of |G_final|
        ([0.5, 0.5, 1e-7, -1e-7, 0.0], 30),  # G_final = 0: absolute 1e-6
        ([0.5, 2e-6, 1e-7, -1e-7, 0.0], 30),
        ([np.nan, 10.0, 10.0, 10.0, 10.0], 20),  # not yet evaluated: never within
        ([10.0, 10.1, 9.9, 10.0, 10.0], 10),  # exactly at the 1 % boundary counts
    ],
)
def test_return_convergence_hand_made(history, want):
    got = rl.return_convergence(np.array([history]), EPS)
    assert got.dtype == np.int32 and got.tolist() == [want]


def test_return_convergence_batched_rtol_and_errors():
    h = np.array([[1.0, 5.0, 9.95, 10.05, 10.0], [10.0, 10.0, 3.0, 10.0, 10.0]])
    np.testing.assert_array_equal(rl.return_convergence(h, EPS), [30, 40])
    np.testing.assert_array_equal(rl.return_convergence(h, EPS, rtol=0.0), [50, 40])
    np.testing.assert_array_equal(rl.return_convergence(h, EPS, rtol=0.75), [20, 10])
    np.testing.assert_array_equal(rl.return_convergence(h.astype(np.float32), EPS), [30, 40])
    with pytest.raises(JaxlrlError):
        rl.return_convergence(h, EPS[:4])
    with pytest.raises(JaxlrlError):
        rl.return_convergence(h[0], EPS)
    with pytest.raises(JaxlrlError):
        rl.return_convergence(h, EPS, rtol=-0.1)
