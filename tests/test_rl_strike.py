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
