"""Reachability (move counts, nearest reachable point, confident routes), the reaching bonus
(reaching beats not reaching) and the adaptive episode budget."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from jaxlrl import rl
from jaxlrl.pipeline.config import PLAN_REWARD_DEFAULTS


def _strip(nx=12, ny=3, band=range(2, 10), var_band=1.0):
    """An ``nx × ny`` grid whose columns ``band`` are unconfident (variance ``var_band``),
    the rest confident (1e-3); effector x = column, y = row."""
    ix, iy = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")
    var = np.where(np.isin(ix, list(band)), var_band, 1e-3).reshape(-1)
    eff = np.stack([ix, iy, 0 * ix], -1).reshape(-1, 3).astype(float)
    return rl.make_grid_mdp((nx, ny), var, eff), var


def _sid(ix, iy, ny=3):
    return ix * ny + iy


def test_move_counts_against_hand_values():
    mdp, _ = _strip(nx=5, ny=3, band=())
    d = rl.move_counts(mdp.next_state, _sid(0, 1))
    # 8-neighbour moves: Chebyshev distance
    ix, iy = np.meshgrid(np.arange(5), np.arange(3), indexing="ij")
    np.testing.assert_array_equal(d, np.maximum(np.abs(ix), np.abs(iy - 1)).reshape(-1))
    blocked = np.zeros(15, bool)
    blocked[[_sid(2, 0), _sid(2, 1), _sid(2, 2)]] = True  # a wall: the far side is cut off
    d = rl.move_counts(mdp.next_state, _sid(0, 1), blocked=blocked)
    assert (d[_sid(3, 1)] == -1) and d[_sid(1, 1)] == 1


def test_reaching_beats_not_reaching_where_the_default_reward_does_not():
    """Every route to the target crosses an 8-column unconfident band: under the planner's
    default rewards the exact optimum is never to punch (return 0); with the bonus it
    reaches, and the task is reported as having no confident route."""
    mdp, var = _strip()
    cfg = rl.RewardConfig(**PLAN_REWARD_DEFAULTS, variance_ref=1e-2)
    task = rl.Task("far", rl.Box((10.5, -0.5, -1), (11.5, 2.5, 1)))
    start = _sid(0, 1)
    reach, planned, arrays = rl.assess_task(mdp, task, start, cfg, var <= 1e-2)
    assert reach.reachable and not reach.confident_route and reach.moves == 11
    gamma = 0.99
    before = rl.value_iteration(mdp, rl.stack_tasks([arrays]), gamma)
    assert rl.optimal_return(before, [start])[0] <= 0  # today's default: never punch
    path, _, ok = rl.greedy_path(mdp, arrays, np.asarray(before.q)[0], start, 60)
    assert not bool(ok)
    bonus = rl.reaching_bonus(arrays, reach.moves, gamma)
    boosted = arrays._replace(reward=np.asarray(arrays.reward) + bonus * np.asarray(arrays.target))
    after = rl.value_iteration(mdp, rl.stack_tasks([boosted]), gamma)
    assert rl.optimal_return(after, [start])[0] > 0
    path, n, ok = rl.greedy_path(mdp, boosted, np.asarray(after.q)[0], start, 60)
    assert bool(ok) and int(n) - 1 == reach.moves  # reaches, by a shortest route
    # what the planner does: the same optimum with the penalties scaled down instead
    R = cfg.target_reward
    scaled = rl.scale_penalties(arrays, R / (R + bonus), R)
    opt = rl.value_iteration(mdp, rl.stack_tasks([scaled]), gamma)
    np.testing.assert_allclose(
        np.asarray(opt.q)[0] * (R + bonus) / R, np.asarray(after.q)[0], rtol=1e-9, atol=1e-9
    )
    assert np.asarray(scaled.reward).max() <= R  # returns stay below the optimistic Q = R


def test_the_box_planned_for_an_unreachable_target_gets_its_own_bonus():
    """A target above the grid, beyond an 8-column unconfident band: unreachable, so the
    nearest reachable box (past the band) is planned in its place. ``planned_moves`` counts
    the moves to that box, and its bonus makes the planned box's optimum reach; a bonus for
    one move (the former wiring: ``moves`` is -1 for an unreachable target) leaves it at
    "never punch"."""
    mdp, var = _strip()
    cfg = rl.RewardConfig(**PLAN_REWARD_DEFAULTS, variance_ref=1e-2)
    task = rl.Task("above", rl.Box((10.5, 6.0, -1), (11.5, 7.0, 1)))
    start, gamma, R = _sid(0, 1), 0.99, cfg.target_reward
    reach, planned, arrays = rl.assess_task(mdp, task, start, cfg, var <= 1e-2)
    assert not reach.reachable and reach.moves == -1
    assert reach.nearest.point[:2] == (11.0, 2.0) and reach.planned_moves == 11
    d = rl.move_counts(mdp.next_state, start)
    assert reach.planned_moves == d[np.asarray(arrays.target)].min()
    optimum = {}
    for name, h in (("planned", reach.planned_moves), ("one move", 1)):
        bonus = rl.reaching_bonus(arrays, h, gamma)
        scaled = rl.scale_penalties(arrays, R / (R + bonus), R)
        optimum[name] = rl.optimal_return(
            rl.value_iteration(mdp, rl.stack_tasks([scaled]), gamma), [start]
        )[0]
    assert optimum["planned"] > 0
    assert optimum["one move"] <= 0
    # a reachable target plans itself: its planned moves are its moves
    reach, _, _ = rl.assess_task(
        mdp, rl.Task("far", rl.Box((10.5, -0.5, -1), (11.5, 2.5, 1))), start, cfg, var <= 1e-2
    )
    assert reach.reachable and reach.planned_moves == reach.moves == 11


def test_a_confident_route_is_found_and_needs_no_bonus():
    mdp, var = _strip(band=range(2, 10))
    # a confident gap in the band's top row: a route through confident states exists
    var = var.copy()
    var[[_sid(c, 2) for c in range(2, 10)]] = 1e-3
    mdp = mdp._replace(variance=var)
    cfg = rl.RewardConfig(**PLAN_REWARD_DEFAULTS, variance_ref=1e-2)
    task = rl.Task("far", rl.Box((10.5, -0.5, -1), (11.5, 2.5, 1)))
    reach, _, arrays = rl.assess_task(mdp, task, _sid(0, 1), cfg, var <= 1e-2)
    assert reach.reachable and reach.confident_route
    opt = rl.optimal_return(rl.value_iteration(mdp, rl.stack_tasks([arrays]), 0.99), [_sid(0, 1)])
    assert opt[0] > 0


def test_unreachable_target_names_the_nearest_point_and_a_reachable_box():
    mdp, var = _strip(band=())
    task = rl.Task("high", rl.Box((4.0, 7.0, -1.0), (5.0, 8.0, 1.0)))  # rows reach y = 2 only
    start = _sid(0, 1)
    reach, planned, arrays = rl.assess_task(mdp, task, start, rl.RewardConfig(), var < 1)
    assert not reach.reachable and "no grid pose" in reach.reason
    near = reach.nearest
    assert near.distance == pytest.approx(5.0) and np.allclose(near.point[1], 2.0)
    assert 4 <= near.point[0] <= 5 and near.state != start
    lo, hi = np.array(near.box.lo), np.array(near.box.hi)
    np.testing.assert_allclose(hi - lo, [1.0, 1.0, 2.0])
    assert planned.target == near.box and np.asarray(arrays.target)[near.state]
    rl.check_start(mdp, arrays, start)  # the planned box is reachable from the start
    # an obstacle wall cuts the target off: unreachable without passing it
    wall = rl.Box((5.5, -1.0, -1.0), (6.5, 3.0, 1.0))
    task = rl.Task("walled", rl.Box((9.5, 0.5, -1), (10.5, 1.5, 1)), obstacles=(wall,))
    reach, planned, arrays = rl.assess_task(mdp, task, start, rl.RewardConfig(), var < 1)
    assert not reach.reachable and "without passing an obstacle" in reach.reason
    assert reach.nearest.point[0] == 5.0 and reach.nearest.distance == pytest.approx(4.5)
    rl.check_start(mdp, arrays, start)


def test_a_start_inside_the_target_gets_a_box_it_can_enter():
    """The start's effector is already inside the box: nothing can enter it, so the task is
    unreachable and planned as the nearest box of the same size that leaves the start
    outside and that the start reaches."""
    mdp, var = _strip(band=())
    task = rl.Task("here", rl.Box((-0.5, 0.5, -1), (0.5, 1.5, 1)))
    start = _sid(0, 1)
    reach, planned, arrays = rl.assess_task(mdp, task, start, rl.RewardConfig(), var < 1)
    assert not reach.reachable and "already puts" in reach.reason
    box = reach.nearest.box
    assert planned.target == box and np.allclose(np.subtract(box.hi, box.lo), [1, 1, 2])
    assert not box.contains(np.asarray(mdp.effector)[start][None])[0]
    rl.check_start(mdp, arrays, start)  # the start is outside it and reaches it
    assert reach.planned_moves >= 1


def test_a_box_that_holds_every_pose_gets_no_box_to_plan():
    """The box holds the start's effector and every other: no box of its size can be
    entered from the start, so the task is unreachable with no reachable box."""
    mdp, var = _strip(band=())
    task = rl.Task("all", rl.Box((-100, -100, -100), (100, 100, 100)))
    start = _sid(0, 1)
    reach, planned, _ = rl.assess_task(mdp, task, start, rl.RewardConfig(), var < 1)
    assert not reach.reachable and "already puts" in reach.reason
    assert "no box can be entered" in reach.reason
    assert reach.nearest.box is None and reach.nearest.state != start


def test_a_start_no_move_leaves_has_no_reachable_box():
    mdp, var = _strip(band=())
    nxt = np.asarray(mdp.next_state).copy()
    start = _sid(0, 1)
    nxt[start] = start  # every move from the start stays
    stuck = mdp._replace(next_state=nxt)
    task = rl.Task("far", rl.Box((9.5, 0.5, -1), (10.5, 1.5, 1)))
    reach, planned, _ = rl.assess_task(stuck, task, start, rl.RewardConfig(), var < 1)
    assert not reach.reachable and "no move leaves the start" in reach.reason
    assert reach.nearest.box is None and reach.nearest.state == start
    assert reach.nearest.distance == pytest.approx(9.5)
    assert reach.nearest.to_dict()["reachable_box"] is None and planned.target == task.target


# ------------------------------------------------------------------ the adaptive budget

CFG = rl.LearnerConfig(
    episodes=400, max_steps=60, alpha=0.3, lam=0.3, trace="replacing", epsilon=0.1,
    eval_every=10, budget="adaptive", settle_window=40,
)  # fmt: skip


@pytest.fixture(scope="module")
def adaptive_run():
    mdp, var = _strip(band=())
    rcfg = rl.RewardConfig(step_reward=-0.05, target_reward=5.0)
    tasks = [
        rl.Task("near", rl.Box((3.5, 0.5, -1), (4.5, 1.5, 1))),
        rl.Task("far", rl.Box((10.5, 0.5, -1), (11.5, 1.5, 1))),
    ]
    arrays = rl.stack_tasks([rl.compile_task(mdp, t, rcfg) for t in tasks])
    starts = np.array([_sid(0, 1)] * 2)
    return mdp, arrays, starts, rl.run_batch(mdp, arrays, starts, [0, 1, 2, 3], CFG)


def test_adaptive_budget_stops_at_the_first_settled_block_and_reports_it(adaptive_run):
    mdp, arrays, starts, res = adaptive_run
    run = res.steps.shape[1]
    assert run < CFG.episodes and run % CFG.eval_every == 0
    assert res.returns.shape == res.steps.shape and res.eval_episodes[-1] == run
    assert res.greedy_returns.shape == (8, run // CFG.eval_every)
    assert rl.tasks_settled(res.greedy_returns, res.task_index, CFG).all()
    for k in range(1, res.greedy_returns.shape[1]):  # no earlier block had settled
        assert not rl.tasks_settled(res.greedy_returns[:, :k], res.task_index, CFG).all()
    # the same learners under a fixed budget of that many episodes: the same Q-tables
    fixed = dataclasses.replace(CFG, budget="fixed", episodes=run)
    ref = rl.run_batch(mdp, arrays, starts, [0, 1, 2, 3], fixed)
    np.testing.assert_array_equal(ref.q, res.q)


def test_adaptive_budget_runs_to_its_cap_when_the_learners_do_not_settle(adaptive_run):
    mdp, arrays, starts, _ = adaptive_run
    cfg = dataclasses.replace(CFG, episodes=30)  # a window of 40 cannot fit in 30 episodes
    res = rl.run_batch(mdp, arrays, starts, [0, 1], cfg)
    assert res.steps.shape[1] == 30
    assert not rl.settled_learners(res.greedy_returns, cfg).any()


def test_settled_learners_against_hand_values():
    cfg = dataclasses.replace(CFG, settle_window=20, settle_rtol=0.01)  # w = 2 evaluations
    g = np.array(
        [
            [1.0, 2.0, 2.0, 2.0, np.nan],  # last three equal: settled
            [2.0, 1.0, 2.0, 2.0, np.nan],  # moved within the window
            [0.0, 5.0, 5.0, 5.01, np.nan],  # within 1 % of the last
        ]
    )
    np.testing.assert_array_equal(rl.settled_learners(g, cfg), [True, False, True])
    assert not rl.settled_learners(g[:, :2], cfg).any()  # fewer than w + 1 evaluations
    np.testing.assert_array_equal(
        rl.tasks_settled(g, np.array([0, 0, 1]), dataclasses.replace(cfg, settle_fraction=0.5)),
        [True, True],
    )


def test_a_start_inside_an_obstacle_gets_a_reachable_box_without_it():
    mdp, var = _strip(band=())
    around = rl.Box((-0.5, 0.5, -1), (1.5, 1.5, 1))  # the start's effector is inside it
    task = rl.Task("o", rl.Box((9.5, 0.5, -1), (10.5, 1.5, 1)), obstacles=(around,))
    reach, planned, arrays = rl.assess_task(mdp, task, _sid(0, 1), rl.RewardConfig(), var < 1)
    assert not reach.reachable and "inside an obstacle" in reach.reason
    assert planned.obstacles == () and reach.nearest.distance == 0.0
    rl.check_start(mdp, arrays, _sid(0, 1))


class _Killed(Exception):
    pass


def test_adaptive_resume_equals_uninterrupted(adaptive_run, tmp_path):
    mdp, arrays, starts, full = adaptive_run
    seeds, run = [0, 1, 2, 3], full.steps.shape[1]
    ck = tmp_path / "run"
    save = rl.run_checkpointer(ck, CFG, arrays, starts, seeds, every=20)

    def kill(event):
        if event.episodes_done == 20:
            raise _Killed

    with pytest.raises(_Killed):  # a run killed right after its checkpoint at episode 20
        rl.run_batch(mdp, arrays, starts, seeds, CFG, on_block=rl.chain_hooks(save, kill))
    initial = rl.restore_run_state(ck, CFG, mdp, arrays, starts, seeds)
    assert initial[1] == 20
    resumed = rl.run_batch(mdp, arrays, starts, seeds, CFG, initial=initial, on_block=save)
    stop = rl.restore_run_state(ck, CFG, mdp, arrays, starts, seeds)
    assert stop[1] == run  # the block it stopped at is saved
    again = rl.run_batch(mdp, arrays, starts, seeds, CFG, initial=stop)  # nothing left to run
    for res in (resumed, again):
        for name in full._fields:
            np.testing.assert_array_equal(getattr(res, name), getattr(full, name), err_msg=name)
