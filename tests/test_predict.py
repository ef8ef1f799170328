"""Predictions: reproduce training frames, variance lowest near data, dynamics, projection, grid."""

import numpy as np
import pytest

from jaxlrl.latent import FitConfig, dynamics_predict, fit, predict, project, rollout
from jaxlrl.latent.synthetic import cycles_dataset


@pytest.fixture(scope="module")
def gpdm_fit():
    y, s, _ = cycles_dataset(3, 2, 20, 10, seed=0)
    m, info = fit(y, s, FitConfig(model="gpdm", iters=60))
    return y, s, m


def test_prediction_at_training_latents_reproduces_frames(gpdm_fit):
    y, s, m = gpdm_fit
    mean, var = predict(m, m.x)
    assert mean.shape == y.shape and var.shape == (y.shape[0],)
    assert np.sqrt(np.mean((np.asarray(mean) - y) ** 2)) < 0.05 * y.std()


def test_variance_lowest_near_data(gpdm_fit):
    y, s, m = gpdm_fit
    x = np.asarray(m.x)
    _, var_train = predict(m, x)
    far = x.mean(0) + 3 * (x.max(0) - x.min(0))
    _, var_far = predict(m, far[None])
    assert np.max(var_train) < 0.1 * float(var_far[0])
    from jaxlrl.latent.predict import grid_points

    gx, gy, pts = grid_points(x, shape=(30, 20))
    _, vg = predict(m, pts)
    vg = np.asarray(vg)
    dmin = np.min(np.linalg.norm(pts[:, None] - x[None], axis=-1), axis=1)
    low = vg <= np.quantile(vg, 0.1)
    assert np.median(dmin[low]) < np.median(dmin[~low])


def test_dynamics_and_rollout(gpdm_fit):
    y, s, m = gpdm_fit
    x = np.asarray(m.x)
    mean, var = dynamics_predict(m, x[s[0] : s[0] + 5])
    assert mean.shape == (5, 2) and np.all(np.asarray(var) >= 0)
    step = np.median(np.linalg.norm(np.diff(x[:20], axis=0), axis=1))
    assert np.max(np.linalg.norm(np.asarray(mean) - x[1:6], axis=1)) < 3 * step
    traj = rollout(m, x[:1], 10)
    assert traj.shape == (11, 2) and np.all(np.isfinite(np.asarray(traj)))
    np.testing.assert_allclose(traj[1], mean[0], rtol=1e-10)


def test_optimisation_projection_lands_near_latents(gpdm_fit):
    y, s, m = gpdm_fit
    x = np.asarray(m.x)
    idx = np.arange(0, y.shape[0], 10)
    xp = np.asarray(project(m, y[idx]))
    span = np.linalg.norm(x.max(0) - x.min(0))
    assert np.max(np.linalg.norm(xp - x[idx], axis=1)) < 0.05 * span
