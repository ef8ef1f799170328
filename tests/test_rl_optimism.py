"""The reach bound (``rl.reach_bound``): an upper bound of Q*, exact where nothing costs."""

from __future__ import annotations

import numpy as np
import pytest

from jaxlrl import rl
from jaxlrl.errors import JaxlrlError
from jaxlrl.rl import Box, RewardConfig, Task, compile_task, make_grid_mdp, stack_tasks

NX, NY = 9, 7


def _mdp(var):
    ix, iy = np.meshgrid(np.arange(NX), np.arange(NY), indexing="ij")
    eff = np.stack([ix, iy, 0 * ix], -1).reshape(-1, 3).astype(float)
    return make_grid_mdp((NX, NY), var, eff)


def _bfs_np(next_state, target, terminal, blocked):
    """Independent reference: a breadth-first search backwards from the targets."""
    S = next_state.shape[0]
    d = np.full(S, -1)
    d[target] = 0
    frontier = list(np.flatnonzero(target))
    while frontier:
        nxt = []
        for s in range(S):
            if d[s] >= 0 or terminal[s] or blocked[s]:
                continue
            if any(d[s2] == d[frontier[0]] and not blocked[s2] for s2 in next_state[s]):
                d[s] = d[frontier[0]] + 1
                nxt.append(s)
        frontier = nxt
    return d


@pytest.fixture(scope="module")
def tasks():
    rng = np.random.default_rng(3)
    mdp = _mdp(rng.uniform(0.01, 1.0, NX * NY))
    target = Box((6.5, 4.5, -1), (7.5, 5.5, 1))
    wall = Box((3.5, -0.5, -1), (4.5, 4.5, 1))
    cfgs = [
        RewardConfig(target_reward=5.0),
        RewardConfig(target_reward=5.0, variance_weight=0.0),
        RewardConfig(target_reward=5.0, obstacle_mode="block", obstacle_penalty=2.0),
        RewardConfig(target_reward=5.0, obstacle_mode="terminate"),
    ]
    obst = [(), (), (wall,), (wall,)]
    arrays = [compile_task(mdp, Task("t", target, obstacles=o), c) for o, c in zip(obst, cfgs)]
    return mdp, stack_tasks(arrays)


def test_moves_match_breadth_first_search(tasks):
    mdp, st = tasks
    d = rl.moves_to_target(mdp.next_state, st)
    for t in range(d.shape[0]):
        ref = _bfs_np(
            np.asarray(mdp.next_state),
            np.asarray(st.target[t]) & np.asarray(st.terminal[t]),
            np.asarray(st.terminal[t]),
            np.asarray(st.blocked[t]),
        )
        np.testing.assert_array_equal(d[t], ref)
    assert (d[2] > d[1]).any()  # the wall makes some states farther (positive control)


@pytest.mark.parametrize("gamma", [0.9, 0.99])
def test_bound_is_above_the_optimum_and_exact_without_costs(tasks, gamma):
    mdp, st = tasks
    u = rl.reach_bound(mdp.next_state, st, gamma)
    q = np.asarray(rl.value_iteration(mdp, st, gamma).q)
    assert u.shape == q.shape
    assert np.all(u >= q - 1e-9)
    # task 1: no variance term, no obstacle: every reward is 0 but the target's, so U = Q*
    np.testing.assert_allclose(u[1], q[1], atol=1e-9)
    assert np.any(u[0] > q[0] + 1e-3)  # costs make it a strict bound elsewhere


def test_positive_rewards_need_a_discount(tasks):
    mdp, st = tasks
    st = st._replace(reward=np.asarray(st.reward) + 0.1)
    u = rl.reach_bound(mdp.next_state, st, 0.9)
    assert np.all(u >= np.asarray(rl.value_iteration(mdp, st, 0.9).q) - 1e-9)
    with pytest.raises(JaxlrlError, match="gamma"):
        rl.reach_bound(mdp.next_state, st, 1.0)


def _barrier():
    """A 24 × 16 grid: a confident basin around the start, a two-row band of unconfident
    states every route must cross, the target behind it."""
    nx, ny = 24, 16
    ix, iy = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")
    var = np.where((iy >= 9) & (iy <= 10), 1.0, 0.01).reshape(-1)
    mdp = _mdp_shape((nx, ny), var)
    rc = RewardConfig(variance_scale="excess", variance_ref=0.1, confidence_penalty=1.0)
    task = Task("t", Box((19.5, 13.5, -1), (20.5, 14.5, 1)))
    return mdp, stack_tasks([compile_task(mdp, task, rc)]), np.array([2 * ny + 2])


def _mdp_shape(shape, var):
    ix, iy = np.meshgrid(np.arange(shape[0]), np.arange(shape[1]), indexing="ij")
    eff = np.stack([ix, iy, 0 * ix], -1).reshape(-1, 3).astype(float)
    return make_grid_mdp(shape, var, eff)


def test_reach_bound_learners_find_the_optimum_where_constant_optimism_does_not():
    """The planner's learners (adaptive budget) across an unconfident band: with the former
    defaults (a constant optimistic Q = 10, α = 0.5, λ = 0.5) most seeds settle on a longer
    route; with the planner's defaults (the reach bound, α = 1, λ = 0) every seed's greedy
    return is within 1 % of value iteration's optimum."""
    from jaxlrl.pipeline.config import learner_config

    mdp, st, starts = _barrier()
    opt = rl.optimal_return(rl.value_iteration(mdp, st, 0.99), starts)[0]
    assert opt > 0
    within = {}
    old = {"q_init_rule": "constant", "q_init": 10.0, "alpha": 0.5, "lam": 0.5}
    for name, over in (("old", old), ("new", {})):
        cfg = learner_config(over)
        res = rl.run_batch(mdp, st, starts, np.arange(12), cfg)
        assert res.success.all()
        within[name] = float(np.mean(res.greedy_returns[:, -1] >= 0.99 * opt))
    assert learner_config().q_init_rule == "reach_bound"
    assert within["old"] < 0.8  # the former rule's learners settle short of the optimum
    assert within["new"] == 1.0


def test_greedy_learners_never_value_a_move_below_its_optimum():
    """From the reach bound (>= Q*), greedy one-step backups keep every value >= Q*
    (Q(s, a) <- r + γ max Q(s') >= r + γ max Q*(s') = Q*(s, a)), so no learner gives up on
    a move worth taking: the planner's ε = 0. The former default's ε-exploration (0.02,
    × 0.9 per episode) backs an exploratory move's value up on-policy and leaves values
    below Q* (by up to a third of the target reward here), where a greedy learner never
    looks again (the positive control). Values are float32: 1e-5 of slack."""
    from jaxlrl.pipeline.config import learner_config

    mdp, st, starts = _barrier()
    q_star = np.asarray(rl.value_iteration(mdp, st, 0.99).q)[0]
    assert learner_config().epsilon == 0.0
    below = {}
    for name, over in (("greedy", {}), ("former", {"epsilon": 0.02, "epsilon_decay": 0.9})):
        cfg = learner_config({**over, "episodes": 300, "budget": "fixed"})
        res = rl.run_batch(mdp, st, starts, np.arange(8), cfg)
        gap = q_star[None] - np.asarray(res.q, np.float64)
        below[name] = float(gap.max())
        if name == "greedy":
            assert res.success.all()
    assert below["greedy"] < 1e-5
    assert below["former"] > 1.0
