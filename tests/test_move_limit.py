"""The move limit: grid moves longer than a pose step are stays (``rl.limit_moves``,
``PlanConfig.max_move_step``, ``--max-move-step``)."""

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
from jaxlrl.pipeline.config import DEFAULT_MAX_MOVE_STEP
from jaxlrl.pipeline.metrics import joint_step, move_steps
from jaxlrl.pipeline.plan import prepare_tasks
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
    limited_cfg = dataclasses.replace(cfg, max_move_step=limit)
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
