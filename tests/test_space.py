"""The planning state space: latent grid predictions composed with FK."""

from __future__ import annotations

import numpy as np
import pytest

from jaxlrl import motion, rl
from jaxlrl.errors import JaxlrlError
from jaxlrl.latent import FitConfig, fit, grid_points, predict
from jaxlrl.latent.synthetic import cycles_dataset
from jaxlrl.pipeline.space import (
    confidence_bound,
    confidence_reference,
    grid_state,
    make_grid,
    variance_grid,
)


def test_grid_requires_two_dims():
    y, s, _ = cycles_dataset(3, 2, 20, 10, seed=0)
    m, _ = fit(y, s, FitConfig(model="pca", latent_dim=3, iters=5))
    with pytest.raises(JaxlrlError, match="2-D latent space"):
        make_grid(m, None)


@pytest.mark.slow
def test_make_grid_on_punching_data():
    ds = motion.make_punching_dataset(0, n_variations=2, n_frames=20)
    m, _ = fit(ds.Y, ds.seq_starts, FitConfig(model="gpdm", iters=30))
    g = make_grid(m, ds.skeleton, shape=(12, 10))
    gx, gy = g.axes
    assert g.points.shape == (120, 2) and len(gx) == 12 and len(gy) == 10
    np.testing.assert_allclose(g.points[3 * 10 + 7], [gx[3], gy[7]])
    assert g.mean_pose.shape == (120, ds.Y.shape[1]) and g.variance.shape == (120,)
    j = motion.fk(ds.skeleton, g.mean_pose)
    np.testing.assert_allclose(g.joints, j, rtol=1e-12)
    np.testing.assert_allclose(g.fist, j[:, motion.effector_index(ds.skeleton, "left_fist")])
    x = np.asarray(m.x)
    assert x.min(0)[0] > float(gx[0]) and x.max(0)[0] < float(gx[-1])
    # the variance-only grid matches, and grid_state is the nearest grid point
    _, _, var = variance_grid(m, shape=(12, 10))
    np.testing.assert_allclose(var, np.asarray(g.variance))
    _, _, pts = grid_points(x, shape=(12, 10))
    np.testing.assert_allclose(np.asarray(predict(m, pts)[1]), var)
    p = x[5]
    d = np.sum((np.asarray(g.points) - p) ** 2, -1)
    assert grid_state(g, p) == int(np.argmin(d))
    assert grid_state(g, p) == rl.nearest_state(rl.mdp_from_latent_grid(g), p)


def test_confidence_reference_at_a_stated_resolution_on_any_grid():
    ds = motion.make_punching_dataset(0, n_variations=2, n_frames=20)
    m, _ = fit(ds.Y, ds.seq_starts, FitConfig(model="gpdm", iters=30))
    coarse = make_grid(m, ds.skeleton, shape=(12, 10))
    fine = make_grid(m, ds.skeleton, shape=(36, 30))
    assert coarse.reference is None and fine.reference is None
    # the same shape stated: the grid's own reference, bit for bit
    same = make_grid(m, ds.skeleton, shape=(12, 10), reference_shape=(12, 10))
    assert same.reference is None
    own = confidence_reference(coarse, m.x)
    np.testing.assert_array_equal(confidence_reference(same, m.x), own)
    # its definition: each training latent's nearest grid state's variance, sorted
    pts, var = np.asarray(coarse.points), np.asarray(coarse.variance)
    nearest = np.argmin(((np.asarray(m.x)[:, None] - pts[None]) ** 2).sum(-1), axis=1)
    np.testing.assert_array_equal(own, np.sort(var[nearest]))
    # on the fine grid, stated at 12 x 10: the coarse grid's reference and bound
    fixed = make_grid(m, ds.skeleton, shape=(36, 30), reference_shape=(12, 10))
    np.testing.assert_allclose(confidence_reference(fixed, m.x), own, rtol=1e-12)
    assert confidence_bound(fixed, m.x) == pytest.approx(confidence_bound(coarse, m.x))
    np.testing.assert_array_equal(np.asarray(fixed.variance), np.asarray(fine.variance))
    # measured on the fine grid itself, the reference tightens (nearer states, lower variance)
    assert confidence_bound(fine, m.x) < confidence_bound(coarse, m.x)
    with pytest.raises(JaxlrlError) as err:
        confidence_reference(fixed, np.asarray(m.x)[:-1])
    assert err.value.field == "latents"
    with pytest.raises(JaxlrlError, match="grid shape"):
        make_grid(m, ds.skeleton, shape=(36, 30), reference_shape=(1, 10))
