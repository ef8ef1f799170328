"""Kernels and the hand-written-VJP GP likelihood against NumPy references."""
import os

import numpy as np
import jax
import pytest
import jax.numpy as jnp
from jax.test_util import check_grads

from jaxlrl.latent import native
from jaxlrl.latent.kernels import (dyn_kernel, gp_nll, gp_nll_callback, gp_nll_reference_autodiff,
                                   gp_nll_xla, rbf_gram, rbf_y, sqdist)

NATIVE_ON = os.environ.get(native.DISABLE_ENV) != "0"

# gp_nll on CPU is the native FFI kernel (test_native_kernel_is_built asserts it loaded)
ROUTES = pytest.mark.parametrize("nll", [gp_nll, gp_nll_callback, gp_nll_xla],
                                 ids=["cpu-native", "cpu-callback", "xla"])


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


def _tri(g):
    """Symmetric gradient G -> the upper-triangular form gp_nll returns (2G above, G on)."""
    return np.triu(2.0 * g) - np.diag(np.diag(g))


@ROUTES
def test_gp_nll_custom_vjp_matches_autodiff_and_numerics(nll):
    rng = np.random.default_rng(3)
    k, r = jnp.asarray(_spd(rng, 6)), jnp.asarray(rng.normal(size=(6, 2)))
    # K is read from its upper triangle, so finite differences in ANY direction (also
    # non-symmetric ones, which change only the entries read) must match the VJP
    check_grads(nll, (k, r), order=1, modes=("rev",), eps=1e-5)
    sym = lambda a: 0.5 * (a + a.T)  # noqa: E731
    check_grads(lambda a, r: nll(sym(a), r), (k, r), order=1, modes=("rev",), eps=1e-5)
    g1 = jax.grad(nll, argnums=(0, 1))(k, r)
    g2 = jax.grad(gp_nll_reference_autodiff, argnums=(0, 1))(k, r)  # symmetric form
    np.testing.assert_allclose(g1[0], _tri(np.asarray(g2[0])), rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(g1[1], g2[1], rtol=1e-8, atol=1e-10)
    kinv = np.linalg.inv(np.asarray(k))
    a = kinv @ np.asarray(r)
    np.testing.assert_allclose(g1[0], _tri(0.5 * (2 * kinv - a @ a.T)), rtol=1e-8, atol=1e-10)


def test_gp_nll_reads_only_the_upper_triangle():
    rng = np.random.default_rng(4)
    k, r = _spd(rng, 5), rng.normal(size=(5, 3))
    messy = np.triu(k) + np.tril(rng.normal(size=(5, 5)), -1)  # garbage below the diagonal
    for nll in (gp_nll, gp_nll_callback, gp_nll_xla):
        np.testing.assert_allclose(nll(jnp.asarray(messy), jnp.asarray(r)), _np_gp_nll(k, r),
                                   rtol=1e-11)


@pytest.mark.parametrize("nll", [gp_nll, gp_nll_callback], ids=["cpu-native", "cpu-callback"])
def test_cpu_routes_equal_xla_route_jit_and_vmap(nll):
    rng = np.random.default_rng(5)
    # N = 150 > the native kernel's 64-block, so its recursive factorisations recurse
    ks = jnp.asarray(np.stack([_spd(rng, 150) for _ in range(3)]))
    rs = jnp.asarray(rng.normal(size=(3, 150, 4)))
    vg = lambda f: jax.jit(jax.vmap(jax.value_and_grad(f, argnums=(0, 1))))  # noqa: E731
    (v1, (gk1, gr1)), (v2, (gk2, gr2)) = vg(nll)(ks, rs), vg(gp_nll_xla)(ks, rs)
    np.testing.assert_allclose(v1, v2, rtol=1e-12)
    np.testing.assert_allclose(gk1, gk2, rtol=1e-9, atol=1e-11)
    np.testing.assert_allclose(gr1, gr2, rtol=1e-9, atol=1e-11)
    assert np.all(np.tril(np.asarray(gk1), -1) == 0.0)  # exactly triangular
    for i in range(3):  # the batched call equals one call per element
        np.testing.assert_allclose(v1[i], nll(ks[i], rs[i]), rtol=1e-13)
    np.testing.assert_allclose(jax.vmap(nll)(ks, rs), v1, rtol=1e-13)  # value-only path
    # a batch with one non-positive-definite member poisons that member only
    bad = ks.at[1].set(-ks[1])
    v3, (gk3, gr3) = vg(nll)(bad, rs)
    assert np.isnan(v3[1]) and np.all(np.isnan(gr3[1]))
    assert np.all(np.isnan(np.asarray(gk3[1])[np.triu_indices(150)]))
    np.testing.assert_allclose(np.asarray(v3)[[0, 2]], np.asarray(v1)[[0, 2]], rtol=1e-13)


def test_native_kernel_is_built():
    """The CPU route under test is the native one (CI has a C++ compiler); set
    JAXLRL_NATIVE=0 to test a machine without one."""
    if os.environ.get(native.DISABLE_ENV) == "0":
        assert native.load() is None and "JAXLRL_NATIVE=0" in native.status()
        return
    assert native.load() is not None, native.status()
    assert native.status().startswith("loaded from")


@pytest.mark.skipif(os.environ.get(native.DISABLE_ENV) == "0", reason="native kernel disabled")
@pytest.mark.parametrize("n", [5, 64, 65, 203, 517])
def test_native_recursive_factorisations_match_lapack(n):
    from scipy.linalg import lapack

    lib = native.load()
    rng = np.random.default_rng(n)
    k = np.asfortranarray(_spd(rng, n))
    c = k.copy(order="F")
    assert lib.potrf(c) == 0
    c_ref, _ = lapack.dpotrf(k, lower=1)
    np.testing.assert_allclose(np.tril(c), np.tril(c_ref), rtol=1e-10, atol=1e-12)
    w = c.copy(order="F")
    assert lib.trtri(w) == 0
    np.testing.assert_allclose(np.tril(w) @ np.tril(c), np.eye(n), atol=1e-10)
    lib.lauum(w)
    np.testing.assert_allclose(np.tril(w), np.tril(np.linalg.inv(k)), rtol=1e-9, atol=1e-11)
    bad = k.copy(order="F")
    bad[n // 2, n // 2] = -1.0  # first non-positive leading minor at n//2 + 1 (or earlier)
    info = lib.potrf(bad)
    assert 1 <= info <= n // 2 + 1
    with pytest.raises(ValueError, match="F-ordered float64"):
        lib.potrf(np.ascontiguousarray(k)[:, :-1])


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
    from jaxlrl.latent.kernels import rbf_lin_gram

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
    np.testing.assert_allclose(rbf_lin_gram(wide, *args[1:]), plain(wide, *args[1:]),
                               rtol=1e-12)


def test_sqdist_wide_inputs_match_numpy():
    rng = np.random.default_rng(7)
    a, b = rng.normal(size=(6, 40)), rng.normal(size=(5, 40))
    ref = ((a[:, None] - b[None]) ** 2).sum(-1)
    np.testing.assert_allclose(sqdist(jnp.asarray(a), jnp.asarray(b)), ref, rtol=1e-11)
    np.testing.assert_array_equal(np.diag(sqdist(jnp.asarray(a[:, :3]), jnp.asarray(a[:, :3]))), 0.0)


@ROUTES
def test_gp_nll_nonpositive_matrix_gives_nonfinite(nll):
    k = jnp.asarray([[1.0, 2.0], [2.0, 1.0]])
    assert not np.isfinite(float(nll(k, jnp.ones((2, 1)))))
    v, (gk, gr) = jax.value_and_grad(nll, argnums=(0, 1))(k, jnp.ones((2, 1)))
    assert not np.isfinite(float(v))
    assert not np.all(np.isfinite(np.asarray(gk)))


@pytest.mark.skipif(os.environ.get(native.DISABLE_ENV) == "0", reason="native kernel disabled")
def test_route_is_chosen_at_trace_time_and_not_shared_by_trace_caches():
    rng = np.random.default_rng(8)
    k, r = jnp.asarray(_spd(rng, 12)), jnp.asarray(rng.normal(size=(12, 2)))
    f = lambda k, r: gp_nll(k, r) * 2.0  # noqa: E731

    def hlo(fn):
        return jax.jit(jax.value_and_grad(fn)).lower(k, r).compile().as_text()

    with native.disabled():  # traced first: must not leak into the native trace below
        assert native.TARGET_VALUE_GRAD not in hlo(f)
        assert "callback" in hlo(f)
    text = hlo(f)
    assert native.TARGET_VALUE_GRAD in text and "callback" not in text
    with native.disabled():
        np.testing.assert_allclose(jax.jit(f)(k, r), jax.jit(lambda *a: f(*a) + 0.0)(k, r))
    expected = 2.0 * _np_gp_nll(np.asarray(k), np.asarray(r))
    np.testing.assert_allclose(jax.jit(f)(k, r), expected, rtol=1e-11)


@pytest.mark.parametrize("mode", ["side-by-side", "one-after-the-other", "fallback"])
def test_gp_nll_pair_equals_two_calls(mode):
    from jaxlrl.latent.kernels import gp_nll_pair

    rng = np.random.default_rng(9)
    k1 = jnp.asarray(np.stack([_spd(rng, 130) for _ in range(2)]))
    k2 = jnp.asarray(np.stack([_spd(rng, 97) for _ in range(2)]))
    r1, r2 = jnp.asarray(rng.normal(size=(2, 130, 5))), jnp.asarray(rng.normal(size=(2, 97, 2)))

    def pair_sum(a, b, c, d):
        v1, v2 = gp_nll_pair(a, b, c, d)
        return 2.0 * v1 + 3.0 * v2

    def ref_sum(a, b, c, d):
        return 2.0 * gp_nll_xla(a, b) + 3.0 * gp_nll_xla(c, d)

    vg = lambda f: jax.jit(jax.vmap(jax.value_and_grad(f, argnums=(0, 1, 2, 3))))  # noqa: E731
    ctx = {"side-by-side": native.blas_threads(0), "one-after-the-other": native.blas_threads(1),
           "fallback": native.disabled()}[mode]
    with ctx:
        v1, g1 = vg(pair_sum)(k1, r1, k2, r2)
        vals = jax.jit(jax.vmap(gp_nll_pair))(k1, r1, k2, r2)  # value-only path
        text = jax.jit(pair_sum).lower(k1[0], r1[0], k2[0], r2[0]).compile().as_text()
    v2, g2 = vg(ref_sum)(k1, r1, k2, r2)
    np.testing.assert_allclose(v1, v2, rtol=1e-12)
    for a, b in zip(g1, g2):
        np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-11)
    np.testing.assert_allclose(vals[0], jax.vmap(gp_nll_xla)(k1, r1), rtol=1e-12)
    np.testing.assert_allclose(vals[1], jax.vmap(gp_nll_xla)(k2, r2), rtol=1e-12)
    if NATIVE_ON:
        assert (native.TARGET_PAIR_VALUE in text) == (mode != "fallback")
    # a non-positive-definite second member poisons that value only
    bad = jax.jit(gp_nll_pair)(k1[0], r1[0], -k2[0], r2[0])
    np.testing.assert_allclose(bad[0], gp_nll_xla(k1[0], r1[0]), rtol=1e-12)
    assert np.isnan(bad[1])


def test_native_results_are_bit_reproducible_side_by_side():
    """The pair runs two factorisations on two threads; OpenBLAS's thread count is
    process-wide, so a thread restoring it mid-call once changed the other's rounding."""
    from jaxlrl.latent.kernels import gp_nll_pair

    rng = np.random.default_rng(11)
    k1, k2 = jnp.asarray(_spd(rng, 120)), jnp.asarray(_spd(rng, 114))
    r1, r2 = jnp.asarray(rng.normal(size=(120, 30))), jnp.asarray(rng.normal(size=(114, 2)))
    f = jax.jit(jax.value_and_grad(lambda *a: sum(gp_nll_pair(*a)), argnums=(0, 1, 2, 3)))
    first = [np.asarray(a) for a in jax.tree_util.tree_leaves(f(k1, r1, k2, r2))]
    for _ in range(25):
        again = [np.asarray(a) for a in jax.tree_util.tree_leaves(f(k1, r1, k2, r2))]
        for a, b in zip(first, again):
            np.testing.assert_array_equal(a, b)
