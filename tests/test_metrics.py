"""Continuity metrics against naive reference implementations."""

import numpy as np
import pytest

from jaxlrl.errors import JaxlrlError
from jaxlrl.latent import continuity_metrics, jump_ratios, trustworthiness
from jaxlrl.pipeline.metrics import strike_quality
from jaxlrl.rl import Box


def naive_trust(high, low, k):
    n = len(high)
    dh = np.linalg.norm(high[:, None] - high[None], axis=-1)
    dl = np.linalg.norm(low[:, None] - low[None], axis=-1)
    total = 0.0
    for i in range(n):
        order_h = [j for j in np.argsort(dh[i], kind="stable") if j != i]
        rank = {j: r + 1 for r, j in enumerate(order_h)}
        nn_l = [j for j in np.argsort(dl[i], kind="stable") if j != i][:k]
        nn_h = set(order_h[:k])
        total += sum(rank[j] - k for j in nn_l if j not in nn_h)
    return 1 - 2.0 / (n * k * (2 * n - 3 * k - 1)) * total


def test_trustworthiness_matches_naive():
    rng = np.random.default_rng(0)
    high = rng.normal(size=(40, 6))
    low = high[:, :2] + 0.3 * rng.normal(size=(40, 2))
    for k in (3, 7):
        assert trustworthiness(high, low, k) == pytest.approx(naive_trust(high, low, k), abs=1e-12)
        assert trustworthiness(low, high, k) == pytest.approx(naive_trust(low, high, k), abs=1e-12)
    assert trustworthiness(high, high, 5) == pytest.approx(1.0)


def test_jump_ratio_and_rmse():
    x = np.array([[0.0, 0], [1, 0], [2, 0], [6, 0], [7, 0], [0, 5], [0, 6], [0, 7]])
    r = jump_ratios(x, np.array([0, 5]))
    np.testing.assert_allclose(r, [4.0 / 1.0, 1.0])
    y = np.arange(16.0).reshape(8, 2)
    m = continuity_metrics(y, x, np.array([0, 5]), k=2, Y_rec=y + 0.5)
    assert m["rmse"] == pytest.approx(0.5) and m["max_jump_ratio"] == pytest.approx(4.0)
    assert set(m) >= {"rmse", "max_jump_ratio", "trustworthiness", "continuity"}
    m2 = continuity_metrics(y, x, np.array([0, 5]), k=2)  # model-free reconstruction
    assert m2["rmse"] > 0


def test_metric_input_errors():
    with pytest.raises(JaxlrlError, match="same N"):
        continuity_metrics(np.zeros((5, 3)), np.zeros((4, 2)), np.array([0]))
    with pytest.raises(JaxlrlError, match="k must"):
        continuity_metrics(np.zeros((5, 3)), np.zeros((5, 2)), np.array([0]), k=10)


def test_streamed_blocks_and_ties_match_naive(monkeypatch):
    """The row-block streaming (here 3 rows a block) and exact ties (duplicated points,
    on a grid) give the naive full-sort ranks."""
    import importlib

    metrics = importlib.import_module("jaxlrl.latent.metrics")
    monkeypatch.setattr(metrics, "CHUNK_BYTES", 8 * 40 * 3)
    rng = np.random.default_rng(1)
    low = np.round(rng.normal(size=(40, 2)), 0)  # many equal distances
    high = np.concatenate([low, rng.normal(size=(40, 3))], axis=1)
    high[5] = high[6]  # a duplicated frame
    for k in (2, 5):
        assert trustworthiness(high, low, k) == pytest.approx(naive_trust(high, low, k), abs=1e-12)
        assert trustworthiness(low, high, k) == pytest.approx(naive_trust(low, high, k), abs=1e-12)


def test_strike_quality_against_hand_values():
    box = Box((9.0, -1.0, -1.0), (11.0, 1.0, 1.0))
    # straight along x into the box: directness 1, no retraction
    p = np.array([[0, 0, 0], [3, 0, 0], [6, 0, 0], [9, 0, 0], [10, 0, 0]], float)
    hit = np.array([False, False, False, True, True])
    assert strike_quality(p, hit, box) == (1.0, 0)
    # out 3, back 2 (> 0.1 x 9 from the best so far), then in: one retraction;
    # path length 3 + 2 + 8 = 13 for a straight distance of 9
    p = np.array([[0, 0, 0], [3, 0, 0], [1, 0, 0], [9, 0, 0]], float)
    d, r = strike_quality(p, np.array([False, False, False, True]), box)
    assert d == pytest.approx(9 / 13) and r == 1
    # a small wobble below the threshold is not a retraction
    p = np.array([[0, 0, 0], [3, 0, 0], [2.5, 0, 0], [9, 0, 0]], float)
    assert strike_quality(p, np.array([False, False, False, True]), box)[1] == 0
    assert strike_quality(p, np.zeros(4, bool), box) == (None, None)
