"""Reward variance scales: log normalises log-variance like linear; excess is 0 below a ref."""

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


def test_excess_variance_reward_hand_computed():
    """``"excess"``: 0 up to the reference, then ``-w`` × the fraction of the log-excess."""
    mdp, var = _mdp()  # var = logspace(-6, 0, 12): ln var_max = 0
    task = rl.Task(name="t", target=rl.Box((10.5, -1, -1), (11.5, 1, 1)))
    ref = 1e-2
    cfg = rl.RewardConfig(
        variance_weight=2.0, target_reward=5.0, variance_scale="excess", variance_ref=ref
    )
    ta = rl.compile_task(mdp, task, cfg)
    lv, lref = np.log(var), np.log(ref)
    expected = np.array([-2.0 * max(0.0, x - lref) / (0.0 - lref) for x in lv])
    expected[11] += 5.0
    np.testing.assert_allclose(np.asarray(ta.reward), expected, rtol=1e-12, atol=1e-12)
    reward = np.asarray(ta.reward)
    assert np.all(reward[var <= ref] == 0.0)
    assert np.all(reward[(var > ref) & (np.arange(12) != 11)] < 0)
    # by hand: state 10 has var = 10^(-6/11), ln-excess (2 - 6/11) ln 10 over 2 ln 10
    np.testing.assert_allclose(reward[10], -2.0 * (2 - 6 / 11) / 2, rtol=1e-12)
    # a reference above every state's variance: no variance reward anywhere
    high = rl.RewardConfig(target_reward=5.0, variance_scale="excess", variance_ref=2.0)
    np.testing.assert_array_equal(
        np.asarray(rl.compile_task(mdp, task, high).reward), 5.0 * (np.arange(12) == 11)
    )


def test_excess_variance_config_roundtrip_and_errors():
    cfg = rl.RewardConfig(variance_scale="excess", variance_ref=3e-4)
    assert rl.RewardConfig.from_dict(cfg.to_dict()) == cfg
    assert cfg.to_dict()["variance_ref"] == 3e-4
    assert rl.RewardConfig.from_dict(rl.RewardConfig().to_dict()) == rl.RewardConfig()
    for bad in (0.0, -1.0, float("nan"), float("inf"), True, "0.1"):
        with pytest.raises(JaxlrlError) as err:
            rl.RewardConfig(variance_scale="excess", variance_ref=bad)
        assert err.value.field == "variance_ref"
    # no reference yet: allowed in a config (the pipeline fills it from the data), refused
    # when a task is compiled
    unset = rl.RewardConfig(variance_scale="excess")
    mdp = rl.make_grid_mdp((2, 2), [0.1, 0.2, 0.3, 0.4], np.zeros((4, 3)))
    task = rl.Task(name="t", target=rl.Box((-1.0, -1.0, -1.0), (1.0, 1.0, 1.0)))
    with pytest.raises(JaxlrlError) as err:
        rl.compile_task(mdp, task, unset)
    assert err.value.field == "variance_ref"


def test_confidence_penalty_hand_computed():
    """``confidence_penalty`` is paid on every state past the reference, on top of the graded
    excess term, and nowhere else."""
    mdp, var = _mdp()
    task = rl.Task(name="t", target=rl.Box((10.5, -1, -1), (11.5, 1, 1)))
    ref = 1e-2
    base = rl.RewardConfig(
        variance_weight=2.0, target_reward=5.0, variance_scale="excess", variance_ref=ref
    )
    pen = rl.RewardConfig(**{**base.to_dict(), "confidence_penalty": 3.0})
    r0 = np.asarray(rl.compile_task(mdp, task, base).reward)
    r1 = np.asarray(rl.compile_task(mdp, task, pen).reward)
    np.testing.assert_allclose(r1 - r0, -3.0 * (var > ref), rtol=0, atol=1e-12)
    # by hand, state 10 (var 10^(-6/11)): graded -2 (2 - 6/11) / 2, plus the penalty -3
    np.testing.assert_allclose(r1[10], -2.0 * (2 - 6 / 11) / 2 - 3.0, rtol=1e-12)
    assert rl.RewardConfig.from_dict(pen.to_dict()) == pen
    for bad in (-1.0, float("nan"), float("inf"), True):
        with pytest.raises(JaxlrlError) as err:
            rl.RewardConfig(confidence_penalty=bad)
        assert err.value.field == "confidence_penalty"
