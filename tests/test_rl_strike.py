"""The direct-strike cost (``RewardConfig.strike_cost``, ``rl.add_strike_cost``)."""

from __future__ import annotations

import numpy as np
import pytest

from jaxlrl import rl
from jaxlrl.errors import JaxlrlError
from jaxlrl.pipeline.metrics import strike_quality

NX, NY = 8, 3


def _swing_grid():
    """Every pose confident; along row 1 the fist moves straight at the target, along rows 0
    and 2 it swings back first (a wind-up), in as many moves."""
    ix, iy = np.meshgrid(np.arange(NX), np.arange(NY), indexing="ij")
    back = np.where(iy != 1, -6.0 * np.sin(np.pi * ix / (NX - 1)), 0.0)
    eff = np.stack([ix + back, 0 * ix, 0 * ix], -1).reshape(-1, 3).astype(float)
    mdp = rl.make_grid_mdp((NX, NY), np.full(NX * NY, 0.01), eff)
    return mdp, eff, 1, rl.Box((6.5, -0.5, -0.5), (7.5, 0.5, 0.5))


def _optimal_strike(weight):
    mdp, eff, start, box = _swing_grid()
    rc = rl.RewardConfig(strike_cost=weight)
    _, _, arrays = rl.assess_task(mdp, rl.Task("t", box), start, rc, np.ones(NX * NY, bool))
    q = np.asarray(rl.value_iteration(mdp, rl.stack_tasks([arrays]), 0.99).q[0])
    path, n, ok = rl.greedy_path(mdp, arrays, q, start, 30)
    path = np.asarray(path)[: int(n)]
    assert bool(ok)
    return strike_quality(eff[path], np.asarray(arrays.target)[path], box)


def test_strike_cost_prefers_the_direct_strike():
    directness, retractions = _optimal_strike(0.0)
    assert retractions >= 1 and directness < 0.8  # the wind-up wins the tie without it
    directness, retractions = _optimal_strike(0.05)
    assert retractions == 0 and directness == pytest.approx(1.0)


def test_strike_cost_values():
    mdp, eff, start, box = _swing_grid()
    arrays = rl.compile_task(mdp, rl.Task("t", box), rl.RewardConfig())
    out = rl.add_strike_cost(arrays, eff, start, box, 0.1)
    d = rl.box_distance(eff, box)
    want = -0.1 * np.minimum(d / d[start], 2.0) * ~np.asarray(arrays.terminal)
    np.testing.assert_allclose(np.asarray(out.reward) - np.asarray(arrays.reward), want)
    assert rl.add_strike_cost(arrays, eff, start, box, 0.0) is arrays
    with pytest.raises(JaxlrlError, match="strike_cost"):
        rl.RewardConfig(strike_cost=-1.0)
    with pytest.raises(JaxlrlError, match="crossing_penalty"):
        rl.RewardConfig(crossing_penalty=float("nan"))


def test_crossing_penalty_applies_only_without_a_confident_route():
    nx, ny = 10, 5
    ix, iy = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")
    eff = np.stack([ix, iy, 0 * ix], -1).reshape(-1, 3).astype(float)
    task = rl.Task("t", rl.Box((8.5, 1.5, -1), (9.5, 2.5, 1)))
    start = 0 * ny + 2
    for gap, crossed in ((False, True), (True, False)):
        band = (ix >= 4) & (ix <= 5) & ~((iy == 0) & gap)  # a confident gap in row 0
        var = np.where(band, 1.0, 0.01).reshape(-1)
        mdp = rl.make_grid_mdp((nx, ny), var, eff)
        base = rl.RewardConfig(variance_scale="excess", variance_ref=0.1, confidence_penalty=1.0)
        rows = []
        for cfg in (base, rl.RewardConfig(**{**base.to_dict(), "crossing_penalty": 0.0})):
            reach, _, arrays = rl.assess_task(mdp, task, start, cfg, var <= 0.1)
            assert reach.confident_route == gap
            rows.append(np.asarray(arrays.reward))
        diff = rows[1] - rows[0]
        if crossed:  # no confident route: the flat penalty is lifted on the band, only there
            np.testing.assert_allclose(diff, np.where(band.reshape(-1), 1.0, 0.0))
        else:
            np.testing.assert_array_equal(diff, 0.0)


def _bow_grid(bow: float = 3.0):
    """Every pose equally confident; along row 1 the fist moves straight at a wide target
    slab, along rows 0 and 2 it bows sideways (``bow``) in as many moves, keeping the same
    distance to the slab at every move (so the strike cost cannot tell the routes apart)."""
    ix, iy = np.meshgrid(np.arange(NX), np.arange(NY), indexing="ij")
    side = np.where(iy != 1, bow * np.sin(np.pi * ix / (NX - 1)) * (iy - 1), 0.0)
    eff = np.stack([ix, side, 0 * ix], -1).reshape(-1, 3).astype(float)
    mdp = rl.make_grid_mdp((NX, NY), np.full(NX * NY, 0.01), eff)
    return mdp, eff, 1, rl.Box((6.5, -20.0, -0.5), (7.5, 20.0, 0.5))


def _first_move_values(reward: rl.RewardConfig):
    """``(Q of the straight first move, best Q of a bowed first move, optimal path quality)``."""
    mdp, eff, start, box = _bow_grid()
    _, _, arrays = rl.assess_task(mdp, rl.Task("t", box), start, reward, np.ones(NX * NY, bool))
    q = np.asarray(rl.value_iteration(mdp, rl.stack_tasks([arrays]), 0.99).q[0])
    nxt = np.asarray(mdp.next_state)[start]
    straight = [a for a in range(len(nxt)) if int(nxt[a]) == (1 * NY + 1)]
    bowed = [a for a in range(len(nxt)) if int(nxt[a]) in ((1 * NY + 0), (1 * NY + 2))]
    path, n, ok = rl.greedy_path(mdp, arrays, q, start, 30)
    path = np.asarray(path)[: int(n)]
    assert bool(ok)
    quality = strike_quality(eff[path], np.asarray(arrays.target)[path], box)
    return float(q[start, straight].max()), float(q[start, bowed].max()), quality


def test_default_preference_picks_the_direct_strike():
    """The planner's default reward (``strike_cost``) makes the straight strike the optimum
    on the swing grid, where without the preference the wind-up ties and wins."""
    from jaxlrl.pipeline.config import reward_config

    def quality(reward):
        mdp, eff, start, box = _swing_grid()
        _, _, arrays = rl.assess_task(mdp, rl.Task("t", box), start, reward, np.ones(NX * NY, bool))
        q = np.asarray(rl.value_iteration(mdp, rl.stack_tasks([arrays]), 0.99).q[0])
        path, n, ok = rl.greedy_path(mdp, arrays, q, start, 30)
        path = np.asarray(path)[: int(n)]
        assert bool(ok)
        return strike_quality(eff[path], np.asarray(arrays.target)[path], box)

    default = reward_config({"variance_ref": 0.1})
    assert default.strike_cost > 0
    assert quality(default) == (pytest.approx(1.0), 0)
    directness, retractions = quality(reward_config({"variance_ref": 0.1, "strike_cost": 0.0}))
    assert retractions >= 1 and directness < 0.8


def test_line_cost_prefers_the_straight_route():
    from jaxlrl.pipeline.config import reward_config

    line = reward_config({"variance_ref": 0.1, "line_cost": 0.3})  # directness.py's choice
    q_straight, q_bowed, (directness, retractions) = _first_move_values(line)
    assert q_straight > q_bowed + 1e-6  # the straight strike is the optimum with it
    assert directness == pytest.approx(1.0) and retractions == 0
    without = reward_config({"variance_ref": 0.1, "line_cost": 0.0})
    q_straight, q_bowed, _ = _first_move_values(without)
    assert q_straight == pytest.approx(q_bowed, abs=1e-9)  # a tie: not the optimum without it


def test_line_cost_values():
    from jaxlrl.rl.reach import add_line_cost, segment_distance

    mdp, eff, start, box = _bow_grid()
    arrays = rl.compile_task(mdp, rl.Task("t", box), rl.RewardConfig())
    out = add_line_cost(arrays, eff, start, box, 0.2)
    p0 = eff[start]
    d0 = float(rl.box_distance(p0, box))
    h = segment_distance(eff, p0, np.clip(p0, box.lo, box.hi))
    want = -0.2 * np.minimum(h / d0, 1.0) * ~np.asarray(arrays.terminal)
    np.testing.assert_allclose(np.asarray(out.reward) - np.asarray(arrays.reward), want)
    assert np.any(want < 0) and np.all(want[np.abs(eff[:, 1]) < 1e-12] == 0)  # 0 on the line
    assert add_line_cost(arrays, eff, start, box, 0.0) is arrays
    with pytest.raises(JaxlrlError, match="line_cost"):
        rl.RewardConfig(line_cost=-1.0)
    with pytest.raises(JaxlrlError, match="line_cost"):
        add_line_cost(arrays, eff, start, box, -0.1)


def test_line_cost_only_on_tasks_with_a_confident_route():
    nx, ny = 10, 5
    ix, iy = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")
    eff = np.stack([ix, iy, 0 * ix], -1).reshape(-1, 3).astype(float)
    task = rl.Task("t", rl.Box((8.5, 1.5, -1), (9.5, 2.5, 1)))
    start = 0 * ny + 0
    for gap in (False, True):
        band = (ix >= 4) & (ix <= 5) & ~((iy == 0) & gap)  # a confident gap in row 0
        var = np.where(band, 1.0, 0.01).reshape(-1)
        mdp = rl.make_grid_mdp((nx, ny), var, eff)
        base = rl.RewardConfig(variance_scale="excess", variance_ref=0.1, confidence_penalty=1.0)
        rows = []
        for w in (0.0, 0.1):
            cfg = rl.RewardConfig(**{**base.to_dict(), "line_cost": w})
            reach, _, arrays = rl.assess_task(mdp, task, start, cfg, var <= 0.1)
            assert reach.confident_route == gap
            rows.append(np.asarray(arrays.reward))
        if gap:  # a confident route: the line cost is paid off the line
            assert np.any(rows[1] < rows[0] - 1e-12)
        else:  # none: the route is a crossing, planned without the line cost
            np.testing.assert_array_equal(rows[1], rows[0])
