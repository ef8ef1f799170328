"""The move limit: grid moves longer than a pose step are stays (``rl.limit_moves``,
``PlanConfig.max_move_step``, ``--max-move-step``), raised where it would split the
confident region (``rl.connected_move_limit``, ``PlanConfig.move_limit_rule``)."""

from __future__ import annotations

import argparse
import dataclasses
import json

import numpy as np
import pytest

from jaxlrl import motion, rl
from jaxlrl import pipeline as P
from jaxlrl.commands._common import move_limit
from jaxlrl.errors import JaxlrlError
from jaxlrl.pipeline.config import DEFAULT_MAX_MOVE_STEP, MOVE_LIMIT_KEEP
from jaxlrl.pipeline.metrics import joint_step, move_steps
from jaxlrl.pipeline.plan import prepare_tasks
from jaxlrl.pipeline.present import move_limit_raised
from jaxlrl.pipeline.report import move_limit_choice
from jaxlrl.pipeline.taskfile import parse_task_dict


def test_limit_moves_turns_long_moves_into_stays():
    """A 3 x 1 grid: the move 0 -> 1 costs 0.5, 1 -> 2 costs 3; with limit 1 only the long
    move (both directions) becomes a stay, every other entry is unchanged."""
    mdp = rl.make_grid_mdp((3, 1), np.ones(3), np.zeros((3, 3)))
    nxt = np.asarray(mdp.next_state)
    pos = np.array([0.0, 0.5, 3.5])
    cost = np.abs(pos[nxt] - pos[:, None])
    lim = rl.limit_moves(mdp, cost, 1.0)
    out = np.asarray(lim.next_state)
    expect = nxt.copy()
    expect[1][nxt[1] == 2] = 1
    expect[2][nxt[2] == 1] = 2
    np.testing.assert_array_equal(out, expect)
    assert out.dtype == np.int32
    assert not np.array_equal(out, nxt)
    with pytest.raises(JaxlrlError, match="move_cost"):
        rl.limit_moves(mdp, cost[:, :3], 1.0)
    with pytest.raises(JaxlrlError, match="move_cost"):
        rl.limit_moves(mdp, np.where(cost > 1, np.nan, cost), 1.0)
    with pytest.raises(JaxlrlError, match="limit"):
        rl.limit_moves(mdp, cost, 0.0)
    # the start can no longer reach state 2, and check_start says so
    task = rl.make_task_arrays(np.zeros(3), np.array([0, 0, 1], bool))
    rl.check_start(mdp, task, 0)
    with pytest.raises(JaxlrlError, match="no target state is reachable"):
        rl.check_start(lim, task, 0)


def test_move_steps_against_hand_values():
    J = np.zeros((2, 2, 3))
    J[1, 0, 0], J[1, 1, 1] = 3.0, 4.0  # joint displacements 3 and 4: RMS sqrt(12.5)
    nxt = np.array([[0, 1], [0, 1]])
    np.testing.assert_allclose(move_steps(J, nxt), [[0, 12.5**0.5], [12.5**0.5, 0]])


@pytest.fixture(scope="module")
def fitted():
    cfg = P.PlanConfig(
        data_variations=2, fit_iters=8, grid_shape=(20, 16), seeds=3, learner={"episodes": 60}
    )
    ds = P.load_dataset(cfg)
    model, _ = P.fit_latent(ds, cfg)
    return cfg, ds, model, P.build_grid(model, ds, cfg)


def _far_task(grid):
    """A box around the fist of the confident state with the largest fist z."""
    fist = np.asarray(grid.fist)
    var = np.asarray(grid.variance)
    conf = np.flatnonzero(var <= np.quantile(var, 0.3))
    f = fist[int(conf[np.argmax(fist[conf, 2])])]
    return parse_task_dict(
        {
            "frame": "ground",
            "units": "data",
            "task": [{"name": "t", "target": {"min": list(f - 0.3), "max": list(f + 0.3)}}],
        },
        file="<test>",
    )


def test_planned_paths_keep_every_move_within_the_limit(fitted):
    """With the limit set to the longest move of the unlimited optimum's path, that path
    stays feasible, longer moves elsewhere become stays, every remaining move is within the
    limit, and the learners' best path respects it."""
    cfg, ds, model, grid = fitted
    tf = _far_task(grid)
    free_cfg = dataclasses.replace(cfg, max_move_step=None, solver="dp")
    free = prepare_tasks(model, ds, grid, tf, free_cfg)
    assert free.limited_moves == 0.0
    step = joint_step(motion.fk_numpy(ds.skeleton, ds.Y), np.asarray(ds.seq_starts))
    opt = P.plan(model, ds, grid, tf, free_cfg).outcomes[0]
    limit = max(float(opt.max_pose_step), 1e-6)
    steps = move_steps(grid.joints, free.mdp.next_state) / step
    assert np.any(steps > limit)  # the limit bites somewhere
    limited_cfg = dataclasses.replace(cfg, max_move_step=limit, move_limit_rule="fixed")
    prep = prepare_tasks(model, ds, grid, tf, limited_cfg)
    nxt = np.asarray(prep.mdp.next_state)
    moved = nxt != np.arange(nxt.shape[0])[:, None]
    assert np.all(move_steps(grid.joints, nxt)[moved] / step <= limit)
    assert prep.limited_moves == pytest.approx(np.mean(steps[steps > 0] > limit), abs=1e-12)
    assert 0.0 < prep.limited_moves < 1.0
    res = P.plan(model, ds, grid, tf, limited_cfg)
    row = res.summary()["tasks"][0]
    assert res.summary()["limited_moves"] == pytest.approx(prep.limited_moves)
    assert row["success_rate"] > 0
    assert row["max_pose_step"] <= limit * (1 + 1e-9)
    # the optimum under the limit is worth at most the unlimited one
    assert prep.optimal_returns[0] <= free.optimal_returns[0] + 1e-9


def test_config_reads_the_limit_and_older_files_mean_none():
    cfg = P.PlanConfig()
    assert cfg.max_move_step == DEFAULT_MAX_MOVE_STEP == 2.0
    d = json.loads(json.dumps(cfg.to_dict()))
    assert P.PlanConfig.from_dict(d).max_move_step == 2.0
    d.pop("max_move_step")
    assert P.PlanConfig.from_dict(d).max_move_step is None
    for bad in (0, -1.0, float("nan"), True, "2"):
        with pytest.raises(JaxlrlError, match="max_move_step"):
            P.PlanConfig(max_move_step=bad)


def test_cli_flag_parses_numbers_and_none():
    assert move_limit("1.5") == 1.5
    assert move_limit("none") is None and move_limit("OFF") is None
    for bad in ("0", "-2", "nan", "inf", "x"):
        with pytest.raises(argparse.ArgumentTypeError, match="frame steps"):
            move_limit(bad)


def _symmetric_costs(nxt: np.ndarray, table: np.ndarray) -> np.ndarray:
    """``[S, A]`` move costs from a symmetric ``[S, S]`` table (the same both ways)."""
    sym = np.maximum(table, table.T)
    return sym[np.arange(nxt.shape[0])[:, None], nxt]


def _largest_piece(nxt: np.ndarray, nodes: np.ndarray) -> int:
    """Largest connected set of ``nodes`` (moves between nodes only), by breadth-first
    search from every node (``rl.move_counts``): the reference for the union-find sweep."""
    best, seen = 0, np.zeros(nxt.shape[0], bool)
    for s in np.flatnonzero(nodes):
        if seen[s]:
            continue
        piece = np.asarray(rl.move_counts(nxt, int(s), allowed=nodes)) >= 0
        piece &= nodes
        seen |= piece
        best = max(best, int(piece.sum()))
    return best


@pytest.mark.parametrize("seed", range(4))
def test_connected_limit_against_breadth_first_search(seed):
    """On random symmetric costs over a 7 x 5 grid with a random node set, the limit is the
    smallest one (>= the floor) at which breadth-first search finds a piece holding half of
    the unlimited largest piece."""
    rng = np.random.default_rng(seed)
    mdp = rl.make_grid_mdp((7, 5), np.ones(35), np.zeros((35, 3)))
    nxt = np.asarray(mdp.next_state)
    cost = _symmetric_costs(nxt, rng.exponential(1.0, (35, 35)))
    nodes = rng.random(35) < 0.8
    floor = float(np.quantile(cost, 0.2))
    got = rl.connected_move_limit(nxt, cost, nodes, floor, MOVE_LIMIT_KEEP)
    full = _largest_piece(nxt, nodes)

    def piece_at(limit):
        return _largest_piece(np.asarray(rl.limit_moves(mdp, cost, limit).next_state), nodes)

    want = next(
        c for c in [floor, *np.unique(cost[cost > floor])] if piece_at(c) >= MOVE_LIMIT_KEEP * full
    )
    assert got == pytest.approx(want)
    assert piece_at(got) >= MOVE_LIMIT_KEEP * full


def test_connected_limit_keeps_the_floor_past_isolated_jumps_and_raises_it_otherwise():
    """A 9 x 1 strip whose moves cost 1, except 10 between states 2|3 (and 5|6 in the
    second case): one jump leaves a piece of 6 of 9 (the floor stands); two jumps leave
    pieces of 3 (the limit becomes 10). Every move costing 3 (a densely sampled capture):
    the limit becomes 3. Non-nodes are not counted."""
    mdp = rl.make_grid_mdp((9, 1), np.ones(9), np.zeros((9, 3)))
    nxt = np.asarray(mdp.next_state)
    nodes = np.ones(9, bool)

    def strip(jumps, base=1.0):
        t = np.full((9, 9), base)
        for j in jumps:
            t[j, j + 1] = t[j + 1, j] = 10.0
        return _symmetric_costs(nxt, t)

    assert rl.connected_move_limit(nxt, strip([2]), nodes, 2.0) == 2.0
    assert rl.connected_move_limit(nxt, strip([2, 5]), nodes, 2.0) == 10.0
    assert rl.connected_move_limit(nxt, strip([], base=3.0), nodes, 2.0) == 3.0
    assert rl.connected_move_limit(nxt, strip([2, 5]), nodes, 2.0, keep=1 / 3) == 2.0
    # states 0-2 are not nodes: the pieces are 3 | 3, each half of the 6 nodes
    assert rl.connected_move_limit(nxt, strip([2, 5]), np.arange(9) > 2, 2.0) == 2.0
    assert rl.connected_move_limit(nxt, strip([2]), np.zeros(9, bool), 2.0) == 2.0
    cost = strip([2])
    for kwargs, field in (
        ({"floor": 0.0}, "floor"),
        ({"floor": float("inf")}, "floor"),
        ({"floor": 2.0, "keep": 0.0}, "keep"),
        ({"floor": 2.0, "keep": 1.5}, "keep"),
    ):
        with pytest.raises(JaxlrlError, match=field):
            rl.connected_move_limit(nxt, cost, nodes, **kwargs)
    with pytest.raises(JaxlrlError, match="move_cost"):
        rl.connected_move_limit(nxt, cost[:, :3], nodes, 2.0)
    with pytest.raises(JaxlrlError, match="move_cost"):
        rl.connected_move_limit(nxt, -cost, nodes, 2.0)


def test_connected_rule_raises_a_limit_that_shatters_the_plan(fitted):
    """A limit far below one move (0.05 frame steps) as given ("fixed") makes nearly every
    move a stay; the default rule raises it to where the confident region holds together,
    plans with it, and says so in summary.json and the report's choices."""
    cfg, ds, model, grid = fitted
    tf = _far_task(grid)
    tiny = dataclasses.replace(cfg, max_move_step=0.05)
    assert tiny.move_limit_rule == "connected"
    raised = prepare_tasks(model, ds, grid, tf, tiny)
    free = np.asarray(rl.mdp_from_latent_grid(grid).next_state)
    moves = free != np.arange(free.shape[0])[:, None]
    all_steps = move_steps(grid.joints, free) / raised.kinematics.step
    assert np.mean(all_steps[moves] > 0.05) > 0.95  # the limit as given: hardly a move left
    assert raised.move_limit > 0.05
    assert raised.limited_moves == pytest.approx(np.mean(all_steps[moves] > raised.move_limit))
    nxt = np.asarray(raised.mdp.next_state)
    moved = nxt != np.arange(nxt.shape[0])[:, None]
    steps = move_steps(grid.joints, nxt) / raised.kinematics.step
    assert np.all(steps[moved] <= raised.move_limit * (1 + 1e-12))
    summary = P.plan(model, ds, grid, tf, tiny).summary()
    assert summary["move_limit"] == pytest.approx(raised.move_limit)
    text = move_limit_choice(tiny.to_dict(), summary)
    assert "raised" in text and "0.05 asked" in text
    line = move_limit_raised({**summary, "config": tiny.to_dict()})
    assert line.startswith("move limit raised from 0.05 to ")
    assert move_limit_raised({**summary, "config": cfg.to_dict(), "move_limit": 2.0}) is None


def test_move_limit_rule_in_config_flags_and_older_files():
    assert P.PlanConfig().move_limit_rule == "connected"
    d = json.loads(json.dumps(P.PlanConfig().to_dict()))
    assert P.PlanConfig.from_dict(d).move_limit_rule == "connected"
    d.pop("move_limit_rule")
    assert P.PlanConfig.from_dict(d).move_limit_rule == "fixed"  # as older runs planned
    with pytest.raises(JaxlrlError, match="move_limit_rule"):
        P.PlanConfig(move_limit_rule="auto")
    from jaxlrl.commands._common import add_move_limit_flag, run_config

    p = argparse.ArgumentParser()
    add_move_limit_flag(p)
    args = p.parse_args(["--move-limit-rule", "fixed"])
    cfg, _ = run_config(args, P.paper_task_file())
    assert cfg.move_limit_rule == "fixed"
    with pytest.raises(SystemExit):
        p.parse_args(["--move-limit-rule", "auto"])


def test_a_start_no_move_leaves_is_reported_and_the_other_tasks_planned(fitted):
    """Under a limit far below one move (0.05 frame steps, "fixed") the guard's grid state
    has no move out: its tasks are ``unreachable`` with no reachable box and the start's own
    fist as the nearest point, while a task started where moves remain is planned as
    usual, in the same plan (no abort)."""
    cfg, ds, model, grid = fitted
    stuck_cfg = dataclasses.replace(cfg, max_move_step=0.05, move_limit_rule="fixed")
    tf = _far_task(grid)
    prep = prepare_tasks(model, ds, grid, tf, stuck_cfg)
    assert prep.idle.tolist() == [True]
    res = P.plan(model, ds, grid, tf, stuck_cfg)  # every task idle: nothing to learn
    (row,) = res.summary()["tasks"]
    start = int(res.start_states[0])
    assert row["status"] == "unreachable" and "no move leaves the start" in row["reason"]
    near = row["nearest_reachable"]
    assert near["reachable_box"] is None and near["state"] == start
    assert np.allclose(near["point"], np.asarray(res.mdp.effector)[start])
    assert row["success_rate"] == 0.0 and len(res.outcomes[0].path) == 1
    assert "t unreachable" in P.summary_table(res.summary())
    fixed = dataclasses.replace(stuck_cfg, learner={"episodes": 70, "budget": "fixed"})
    res = P.plan(model, ds, grid, tf, fixed)  # as wide as a fixed run (merges with slices)
    assert res.batch.steps.shape[1] == 70 and res.batch.eval_episodes[-1] == 70
    assert res.batch.greedy_returns.shape[1] == res.batch.eval_episodes.size
    # a second task, started from a state that keeps its moves under a limit of 2
    limited = dataclasses.replace(cfg, move_limit_rule="fixed")
    nxt = np.asarray(prepare_tasks(model, ds, grid, tf, limited).mdp.next_state)
    stays = nxt == np.arange(nxt.shape[0])[:, None]
    stuck = np.flatnonzero(stays.all(axis=1))
    assert stuck.size, "expected a grid state no move leaves under the fixed limit"
    (t,) = tf.tasks
    raw = {
        "frame": "ground",
        "units": "data",
        "task": [
            {"name": "free", "target": {"min": list(t.target.lo), "max": list(t.target.hi)}},
            {
                "name": "stuck",
                "start": int(stuck[0]),
                "target": {"min": list(t.target.lo), "max": list(t.target.hi)},
            },
        ],
    }
    both = parse_task_dict(raw, file="<test>")
    res = P.plan(model, ds, grid, both, limited)
    free_row, stuck_row = res.summary()["tasks"]
    assert stuck_row["status"] == "unreachable"
    assert stuck_row["nearest_reachable"]["reachable_box"] is None
    assert stuck_row["episodes_run"] == 0 and stuck_row["penalty_scale"] == 1.0
    assert free_row["success_rate"] > 0  # its own target, or the box planned in its place
    alone = parse_task_dict({**raw, "task": raw["task"][:1]}, file="<test>")
    alone = P.plan(model, ds, grid, alone, limited)
    np.testing.assert_array_equal(res.batch.q[: limited.seeds], alone.batch.q)
