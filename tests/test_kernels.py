"""Covariance functions and their fused VJPs against NumPy references."""

import jax
import jax.numpy as jnp
import numpy as np
from jax.test_util import check_grads

from jaxlrl.latent.kernels import (
    DynParams,
    RBFParams,
    dyn_kernel,
    rbf_gram,
    rbf_lin_gram,
    rbf_y,
    sqdist,
)


def test_rbf_y_matches_numpy():
    rng = np.random.default_rng(0)
    xa, xb = rng.normal(size=(5, 2)), rng.normal(size=(4, 2))
    th = np.array([1.3, 0.7, 0.05, 50.0])
    k = rbf_y(jnp.asarray(xa), jnp.asarray(xb), RBFParams(*jnp.log(th)), bias=True, white=False)
    d2 = ((xa[:, None] - xb[None]) ** 2).sum(-1)
    np.testing.assert_allclose(k, th[0] * np.exp(-0.5 * th[1] * d2) + th[2], rtol=1e-12)
    kw = rbf_y(jnp.asarray(xa), jnp.asarray(xa), RBFParams(*jnp.log(th)), bias=False, white=True)
    d2 = ((xa[:, None] - xa[None]) ** 2).sum(-1)
    np.testing.assert_allclose(
        kw, th[0] * np.exp(-0.5 * th[1] * d2) + np.eye(5) / th[3], rtol=1e-12
    )


def test_rbf_clamps_log_hyperparameters():
    x = jnp.zeros((2, 2))
    ky = RBFParams(log_var=50.0, log_gamma=0.0, log_bias=-50.0, log_beta=50.0)
    k = rbf_y(x, x, ky, bias=False, white=False)
    np.testing.assert_allclose(k[0, 0], np.exp(9.0))


def test_dyn_kernel_matches_numpy():
    rng = np.random.default_rng(1)
    xa, xb = rng.normal(size=(6, 4)), rng.normal(size=(3, 4))
    al = np.array([0.9, 1.5, 0.1, 20.0])
    k = dyn_kernel(jnp.asarray(xa), jnp.asarray(xb), DynParams(*jnp.log(al)), white=False)
    d2 = ((xa[:, None] - xb[None]) ** 2).sum(-1)
    np.testing.assert_allclose(k, al[0] * np.exp(-0.5 * al[1] * d2) + al[2] * xa @ xb.T, rtol=1e-12)


def test_rbf_gram_vjp_matches_autodiff_of_the_formula():
    rng = np.random.default_rng(6)
    x = jnp.asarray(rng.normal(size=(9, 3)))
    lv, lg = jnp.asarray(0.3), jnp.asarray(-0.4)
    w = jnp.asarray(rng.normal(size=(9, 9)))  # a non-symmetric cotangent

    def plain(x, lv, lg):
        d2 = jnp.sum((x[:, None, :] - x[None, :, :]) ** 2, -1)
        return jnp.exp(lv - 0.5 * jnp.exp(lg) * d2)

    np.testing.assert_allclose(rbf_gram(x, lv, lg), plain(x, lv, lg), rtol=1e-13)
    g1 = jax.grad(lambda *a: jnp.sum(w * rbf_gram(*a)), argnums=(0, 1, 2))(x, lv, lg)
    g2 = jax.grad(lambda *a: jnp.sum(w * plain(*a)), argnums=(0, 1, 2))(x, lv, lg)
    for a, b in zip(g1, g2):
        np.testing.assert_allclose(a, b, rtol=1e-10, atol=1e-12)
    check_grads(rbf_gram, (x, lv, lg), order=1, modes=("rev",), eps=1e-5)


def test_rbf_lin_gram_vjp_matches_autodiff_of_the_formula():
    rng = np.random.default_rng(10)
    x = jnp.asarray(rng.normal(size=(11, 4)))
    args = (x, jnp.asarray(0.2), jnp.asarray(-0.3), jnp.asarray(-1.1))
    w = jnp.asarray(rng.normal(size=(11, 11)))  # a non-symmetric cotangent

    def plain(x, lv, lg, ll):
        d2 = jnp.sum((x[:, None, :] - x[None, :, :]) ** 2, -1)
        return jnp.exp(lv - 0.5 * jnp.exp(lg) * d2) + jnp.exp(ll) * (x @ x.T)

    np.testing.assert_allclose(rbf_lin_gram(*args), plain(*args), rtol=1e-13)
    g1 = jax.grad(lambda *a: jnp.sum(w * rbf_lin_gram(*a)), argnums=(0, 1, 2, 3))(*args)
    g2 = jax.grad(lambda *a: jnp.sum(w * plain(*a)), argnums=(0, 1, 2, 3))(*args)
    for a, b in zip(g1, g2):
        np.testing.assert_allclose(a, b, rtol=1e-10, atol=1e-12)
    check_grads(rbf_lin_gram, args, order=1, modes=("rev",), eps=1e-5)
    wide = jnp.asarray(rng.normal(size=(5, 20)))  # Q > 16: the dot path
    np.testing.assert_allclose(rbf_lin_gram(wide, *args[1:]), plain(wide, *args[1:]), rtol=1e-12)


def test_sqdist_wide_inputs_match_numpy():
    rng = np.random.default_rng(7)
    a, b = rng.normal(size=(6, 40)), rng.normal(size=(5, 40))
    ref = ((a[:, None] - b[None]) ** 2).sum(-1)
    np.testing.assert_allclose(sqdist(jnp.asarray(a), jnp.asarray(b)), ref, rtol=1e-11)
    np.testing.assert_array_equal(
        np.diag(sqdist(jnp.asarray(a[:, :3]), jnp.asarray(a[:, :3]))), 0.0
    )
