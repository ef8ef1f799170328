"""GPLVM objective and PCA initialisation against NumPy references."""

import jax.numpy as jnp
import numpy as np
from jax.test_util import check_grads

from jaxlrl.latent.gplvm import GPParams, gplvm_objective, pca
from jaxlrl.latent.kernels import DynParams, RBFParams


def np_gplvm(x, log_ky, y, bias, x_prior, jitter):
    th = np.exp(log_ky)
    n, d = y.shape
    d2 = ((x[:, None] - x[None]) ** 2).sum(-1)
    k = (
        th[0] * np.exp(-0.5 * th[1] * d2)
        + (th[2] if bias else 0)
        + np.eye(n) / th[3]
        + jitter * np.eye(n)
    )
    _, logdet = np.linalg.slogdet(k)
    v = (
        0.5 * d * logdet
        + 0.5 * np.trace(np.linalg.solve(k, y @ y.T))
        + 0.5 * n * d * np.log(2 * np.pi)
    )
    if x_prior:
        v += 0.5 * np.sum(x**2) + 0.5 * x.size * np.log(2 * np.pi)
    return v


def _params(rng, n=9, q=2, d=4):
    return GPParams(
        x=jnp.asarray(rng.normal(size=(n, q))),
        ky=RBFParams(*jnp.log(jnp.asarray([1.2, 0.8, 0.01, 30.0]))),
        kx=DynParams(*jnp.zeros(4)),
        log_w=jnp.zeros(d),
    )


def test_gplvm_objective_matches_numpy():
    rng = np.random.default_rng(0)
    p = _params(rng)
    y = rng.normal(size=(9, 4))
    for bias in (True, False):
        for xp in (True, False):
            got = gplvm_objective(p, jnp.asarray(y), bias=bias, x_prior=xp, jitter=1e-6)
            want = np_gplvm(np.asarray(p.x), np.asarray(p.ky), y, bias, xp, 1e-6)
            np.testing.assert_allclose(got, want, rtol=1e-11)


def test_gplvm_objective_gradients():
    rng = np.random.default_rng(1)
    p = _params(rng)
    y = jnp.asarray(rng.normal(size=(9, 4)))
    check_grads(lambda p: gplvm_objective(p, y, bias=True), (p,), order=1, modes=("rev",), eps=1e-5)


def test_pca_matches_svd_and_whitens():
    rng = np.random.default_rng(2)
    y = rng.normal(size=(30, 5)) @ rng.normal(size=(5, 5))
    x = pca(y, 2, whiten=False)
    yc = y - y.mean(0)
    _, s, vt = np.linalg.svd(yc, full_matrices=False)
    np.testing.assert_allclose(np.abs(x), np.abs(yc @ vt[:2].T), rtol=1e-10)
    xw = pca(y, 2, whiten=True)
    np.testing.assert_allclose(xw.std(0), [1.0, 1.0], rtol=1e-12)
    np.testing.assert_allclose(xw.T @ xw / 30, np.eye(2), atol=1e-10)
