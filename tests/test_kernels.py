"""Kernels and the hand-written-VJP GP likelihood against NumPy references."""
import numpy as np
import jax
import jax.numpy as jnp
from jax.test_util import check_grads

from jaxlrl.latent.kernels import dyn_kernel, gp_nll, gp_nll_reference_autodiff, rbf_y


def _np_gp_nll(k, r):
    n, d = r.shape
    _, logdet = np.linalg.slogdet(k)
    return 0.5 * d * logdet + 0.5 * np.trace(np.linalg.solve(k, r) @ r.T) + 0.5 * n * d * np.log(2 * np.pi)


def _spd(rng, n):
    a = rng.normal(size=(n, n))
    return a @ a.T / n + 0.5 * np.eye(n)


def test_rbf_y_matches_numpy():
    rng = np.random.default_rng(0)
    xa, xb = rng.normal(size=(5, 2)), rng.normal(size=(4, 2))
    th = np.array([1.3, 0.7, 0.05, 50.0])
    k = rbf_y(jnp.asarray(xa), jnp.asarray(xb), jnp.log(th), bias=True, white=False)
    d2 = ((xa[:, None] - xb[None]) ** 2).sum(-1)
    np.testing.assert_allclose(k, th[0] * np.exp(-0.5 * th[1] * d2) + th[2], rtol=1e-12)
    kw = rbf_y(jnp.asarray(xa), jnp.asarray(xa), jnp.log(th), bias=False, white=True)
    d2 = ((xa[:, None] - xa[None]) ** 2).sum(-1)
    np.testing.assert_allclose(kw, th[0] * np.exp(-0.5 * th[1] * d2) + np.eye(5) / th[3], rtol=1e-12)


def test_rbf_clamps_log_hyperparameters():
    x = jnp.zeros((2, 2))
    k = rbf_y(x, x, jnp.asarray([50.0, 0.0, -50.0, 50.0]), bias=False, white=False)
    np.testing.assert_allclose(k[0, 0], np.exp(9.0))


def test_dyn_kernel_matches_numpy():
    rng = np.random.default_rng(1)
    xa, xb = rng.normal(size=(6, 4)), rng.normal(size=(3, 4))
    al = np.array([0.9, 1.5, 0.1, 20.0])
    k = dyn_kernel(jnp.asarray(xa), jnp.asarray(xb), jnp.log(al), white=False)
    d2 = ((xa[:, None] - xb[None]) ** 2).sum(-1)
    np.testing.assert_allclose(k, al[0] * np.exp(-0.5 * al[1] * d2) + al[2] * xa @ xb.T, rtol=1e-12)


def test_gp_nll_value_matches_numpy():
    rng = np.random.default_rng(2)
    k, r = _spd(rng, 7), rng.normal(size=(7, 3))
    np.testing.assert_allclose(gp_nll(jnp.asarray(k), jnp.asarray(r)), _np_gp_nll(k, r), rtol=1e-11)
    np.testing.assert_allclose(jax.jit(gp_nll)(k, r), _np_gp_nll(k, r), rtol=1e-11)


def test_gp_nll_custom_vjp_matches_autodiff_and_numerics():
    rng = np.random.default_rng(3)
    k, r = jnp.asarray(_spd(rng, 6)), jnp.asarray(rng.normal(size=(6, 2)))
    # symmetric perturbations only: the VJP is the gradient w.r.t. a symmetric K
    sym = lambda a: 0.5 * (a + a.T)  # noqa: E731
    f = lambda a, r: gp_nll(sym(a), r)  # noqa: E731
    check_grads(f, (k, r), order=1, modes=("rev",), eps=1e-5)
    g1 = jax.grad(gp_nll, argnums=(0, 1))(k, r)
    g2 = jax.grad(gp_nll_reference_autodiff, argnums=(0, 1))(k, r)
    np.testing.assert_allclose(sym(g1[0]), sym(g2[0]), rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(g1[1], g2[1], rtol=1e-8, atol=1e-10)
    kinv = np.linalg.inv(np.asarray(k))
    a = kinv @ np.asarray(r)
    np.testing.assert_allclose(g1[0], 0.5 * (2 * kinv - a @ a.T), rtol=1e-8, atol=1e-10)


def test_gp_nll_nonpositive_matrix_gives_nonfinite():
    k = jnp.asarray([[1.0, 2.0], [2.0, 1.0]])
    assert not np.isfinite(float(gp_nll(k, jnp.ones((2, 1)))))
