"""Reward variance scales: the log scale normalises log-variance exactly like the linear one."""

from __future__ import annotations

import numpy as np
import pytest

from jaxlrl import rl
from jaxlrl.errors import JaxlrlError


def _mdp():
    nx, ny = 4, 3
    S = nx * ny
    var = np.logspace(-6, 0, S)
    eff = np.zeros((S, 3))
    eff[:, 0] = np.arange(S)
    return rl.make_grid_mdp((nx, ny), var, eff), var


@pytest.mark.parametrize("scale", ["linear", "log"])
def test_variance_reward_is_offset_and_scaled(scale):
    mdp, var = _mdp()
    task = rl.Task(name="t", target=rl.Box((10.5, -1, -1), (11.5, 1, 1)))
    cfg = rl.RewardConfig(variance_weight=3.0, target_reward=5.0, variance_scale=scale)
    ta = rl.compile_task(mdp, task, cfg)
    v = np.log(var) if scale == "log" else var
    expected = -3.0 * (v - v.min()) / (v.max() - v.min()) + 5.0 * (np.arange(12) == 11)
    np.testing.assert_allclose(np.asarray(ta.reward), expected, rtol=1e-12, atol=1e-12)
    assert np.asarray(ta.reward)[0] == 0.0  # most confident state scores 0
    if scale == "log":  # a state at 1e-3 (mid-decade) is penalised about half the maximum
        assert np.asarray(ta.reward)[5] < -1.0


def test_bad_variance_scale():
    with pytest.raises(JaxlrlError) as err:
        rl.RewardConfig(variance_scale="sqrt")
    assert err.value.field == "variance_scale"
