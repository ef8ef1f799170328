"""The GP likelihood on every route (native FFI, LAPACK callback, XLA) against NumPy
references; explicit routes; BLAS threads set on the host and restored."""

import functools
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.test_util import check_grads
from threadpoolctl import threadpool_info

from jaxlrl.errors import JaxlrlError
from jaxlrl.latent import native
from jaxlrl.latent.likelihood import (
    blas_threads,
    gp_nll,
    gp_nll_pair,
    gp_nll_reference_autodiff,
    host_impl,
    pair_blas_threads,
    resolve_impl,
)

NATIVE_ON = os.environ.get(native.DISABLE_ENV) != "0"
gp_nll_lapack = functools.partial(gp_nll, impl="lapack")
gp_nll_xla = functools.partial(gp_nll, impl="xla")

# gp_nll ("auto") on CPU is the native FFI kernel (test_native_kernel_is_built asserts it loaded)
ROUTES = pytest.mark.parametrize(
    "nll", [gp_nll, gp_nll_lapack, gp_nll_xla], ids=["cpu-native", "cpu-callback", "xla"]
)


def _blas_counts():
    return [d["num_threads"] for d in threadpool_info() if d["user_api"] == "blas"]


def _np_gp_nll(k, r):
    n, d = r.shape
    _, logdet = np.linalg.slogdet(k)
    return (
        0.5 * d * logdet
        + 0.5 * np.trace(np.linalg.solve(k, r) @ r.T)
        + 0.5 * n * d * np.log(2 * np.pi)
    )


def _spd(rng, n):
    a = rng.normal(size=(n, n))
    return a @ a.T / n + 0.5 * np.eye(n)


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
    for nll in (gp_nll, gp_nll_lapack, gp_nll_xla):
        np.testing.assert_allclose(
            nll(jnp.asarray(messy), jnp.asarray(r)), _np_gp_nll(k, r), rtol=1e-11
        )


@pytest.mark.parametrize("nll", [gp_nll, gp_nll_lapack], ids=["cpu-native", "cpu-callback"])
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
    with pytest.raises(JaxlrlError, match="F-ordered float64"):
        lib.potrf(np.ascontiguousarray(k)[:, :-1])


@ROUTES
def test_gp_nll_nonpositive_matrix_gives_nonfinite(nll):
    k = jnp.asarray([[1.0, 2.0], [2.0, 1.0]])
    assert not np.isfinite(float(nll(k, jnp.ones((2, 1)))))
    v, (gk, gr) = jax.value_and_grad(nll, argnums=(0, 1))(k, jnp.ones((2, 1)))
    assert not np.isfinite(float(v))
    assert not np.all(np.isfinite(np.asarray(gk)))


def test_resolve_impl_is_pure_and_explicit():
    f64, f32 = np.float64, np.float32
    assert resolve_impl("auto", f64, native_available=True) == "native"
    assert resolve_impl("auto", f64, native_available=False) == "lapack"
    assert resolve_impl("auto", f32, native_available=True) == "lapack"  # native is float64
    assert resolve_impl("xla", f64, native_available=True) == "xla"
    assert resolve_impl("lapack", f64, native_available=True) == "lapack"
    with pytest.raises(JaxlrlError, match="unavailable"):
        resolve_impl("native", f64, native_available=False)
    with pytest.raises(JaxlrlError, match="unknown likelihood route"):
        resolve_impl("cuda", f64, native_available=True)
    assert host_impl("auto") == ("native" if NATIVE_ON else "lapack")
    assert host_impl("xla") == "xla"


@pytest.mark.skipif(not NATIVE_ON, reason="native kernel disabled")
def test_route_is_a_static_argument_in_the_jit_cache_key():
    rng = np.random.default_rng(8)
    k, r = jnp.asarray(_spd(rng, 12)), jnp.asarray(rng.normal(size=(12, 2)))
    f = jax.jit(lambda k, r, impl: gp_nll(k, r, impl=impl) * 2.0, static_argnames="impl")

    def hlo(impl):
        return (
            jax.jit(jax.value_and_grad(lambda k, r: gp_nll(k, r, impl=impl)))
            .lower(k, r)
            .compile()
            .as_text()
        )

    lapack = hlo("lapack")  # traced first: must not leak into the native trace below
    assert native.TARGET_VALUE_GRAD not in lapack and "callback" in lapack
    text = hlo("native")
    assert native.TARGET_VALUE_GRAD in text and "callback" not in text
    assert native.TARGET_VALUE_GRAD not in hlo("xla")
    expected = 2.0 * _np_gp_nll(np.asarray(k), np.asarray(r))
    for impl in ("lapack", "native", "xla", "auto", "lapack"):
        np.testing.assert_allclose(f(k, r, impl), expected, rtol=1e-11)


@pytest.mark.parametrize("mode", ["side-by-side", "one-after-the-other", "fallback"])
def test_gp_nll_pair_equals_two_calls(mode):
    rng = np.random.default_rng(9)
    k1 = jnp.asarray(np.stack([_spd(rng, 130) for _ in range(2)]))
    k2 = jnp.asarray(np.stack([_spd(rng, 97) for _ in range(2)]))
    r1, r2 = jnp.asarray(rng.normal(size=(2, 130, 5))), jnp.asarray(rng.normal(size=(2, 97, 2)))

    kw = {
        "side-by-side": {},
        "one-after-the-other": {"side_by_side": False},
        "fallback": {"impl": "lapack"},
    }[mode]
    pair = functools.partial(gp_nll_pair, **kw)

    def pair_sum(a, b, c, d):
        v1, v2 = pair(a, b, c, d)
        return 2.0 * v1 + 3.0 * v2

    def ref_sum(a, b, c, d):
        return 2.0 * gp_nll_xla(a, b) + 3.0 * gp_nll_xla(c, d)

    vg = lambda f: jax.jit(jax.vmap(jax.value_and_grad(f, argnums=(0, 1, 2, 3))))  # noqa: E731
    with blas_threads(pair_blas_threads() if mode == "side-by-side" else None):
        v1, g1 = vg(pair_sum)(k1, r1, k2, r2)
        vals = jax.jit(jax.vmap(pair))(k1, r1, k2, r2)  # value-only path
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
    bad = jax.jit(pair)(k1[0], r1[0], -k2[0], r2[0])
    np.testing.assert_allclose(bad[0], gp_nll_xla(k1[0], r1[0]), rtol=1e-12)
    assert np.isnan(bad[1])


def test_native_results_are_bit_reproducible_side_by_side():
    """The pair runs two factorisations on two threads; OpenBLAS's thread count is
    process-wide, so a thread restoring it mid-call once changed the other's rounding; the
    host now sets it once around the calls."""
    rng = np.random.default_rng(11)
    k1, k2 = jnp.asarray(_spd(rng, 120)), jnp.asarray(_spd(rng, 114))
    r1, r2 = jnp.asarray(rng.normal(size=(120, 30))), jnp.asarray(rng.normal(size=(114, 2)))
    f = jax.jit(jax.value_and_grad(lambda *a: sum(gp_nll_pair(*a)), argnums=(0, 1, 2, 3)))
    with blas_threads(pair_blas_threads()):
        first = [np.asarray(a) for a in jax.tree_util.tree_leaves(f(k1, r1, k2, r2))]
        for _ in range(25):
            again = [np.asarray(a) for a in jax.tree_util.tree_leaves(f(k1, r1, k2, r2))]
            for a, b in zip(first, again):
                np.testing.assert_array_equal(a, b)


def test_blas_threads_restores_the_process_state():
    before = _blas_counts()
    with blas_threads(1):
        assert set(_blas_counts()) == {1}
        rng = np.random.default_rng(12)
        k = jnp.asarray(_spd(rng, 80))
        jax.block_until_ready(jax.grad(lambda k: sum(gp_nll_pair(k, k[:, :3], k, k[:, :2])))(k))
    assert _blas_counts() == before
    with blas_threads(None):
        assert _blas_counts() == before


def _rbf_case(n=60, q=2, d=5, seed=3):
    assert native.load() is not None
    rng = np.random.default_rng(seed)
    x = jnp.asarray(rng.normal(size=(n, q)))
    r = jnp.asarray(rng.normal(size=(n, d)))
    hyp = tuple(jnp.float64(v) for v in (0.3, -0.4, 0.05, 0.02, 1e-8))  # lv, lg, b, white, jit
    return x, hyp, r


def _rbf_unfused(x, lv, lg, b, white, jit, r):
    from jaxlrl.latent.kernels import add_diagonal, rbf_gram

    k = add_diagonal(add_diagonal(rbf_gram(x, lv, lg) + b, white), jit)
    return gp_nll(k, r, impl="native")


@pytest.mark.skipif(not NATIVE_ON, reason="native kernel disabled")
@pytest.mark.parametrize("q", [2, 3])
def test_gp_nll_rbf_equals_kernel_then_likelihood(q):
    """The fused kernel + likelihood: the unfused composition's value (bit for bit: the same
    K, the same factorisation) and gradient in every argument (to rounding), under jit and
    vmap."""
    from jaxlrl.latent.likelihood import gp_nll_rbf

    x, hyp, r = _rbf_case(q=q)
    args = (x, *hyp, r)
    argnums = tuple(range(7))
    v1, g1 = jax.jit(jax.value_and_grad(gp_nll_rbf, argnums=argnums))(*args)
    v2, g2 = jax.jit(jax.value_and_grad(_rbf_unfused, argnums=argnums))(*args)
    assert v1 == v2
    for a, b in zip(g1, g2):
        np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-9 * float(jnp.max(jnp.abs(b))))
    xs = jnp.stack([x, 1.3 * x])
    gv = jax.jit(jax.vmap(jax.grad(gp_nll_rbf), in_axes=(0, *[None] * 6)))(xs, *hyp, r)
    for i in range(2):
        one = jax.grad(gp_nll_rbf)(xs[i], *hyp, r)
        np.testing.assert_allclose(gv[i], one, rtol=1e-9, atol=1e-9 * float(jnp.max(jnp.abs(one))))


@pytest.mark.skipif(not NATIVE_ON, reason="native kernel disabled")
def test_gp_nll_rbf_gradient_numerics():
    from jaxlrl.latent.likelihood import gp_nll_rbf

    x, hyp, r = _rbf_case(n=25, q=2, d=3)
    check_grads(gp_nll_rbf, (x, *hyp[:4], jnp.float64(0.01), r), order=1, modes=["rev"], eps=1e-6)


@pytest.mark.skipif(not NATIVE_ON, reason="native kernel disabled")
def test_gp_nll_rbf_other_platform_branches_equal_native():
    """The XLA branches (GPU, other platforms) of the packed likelihood and the kernel VJP
    give what the native ones give (run here on CPU, called directly)."""
    from jaxlrl.latent import likelihood as lik

    x, (lv, lg, b, white, jit), r = _rbf_case()
    k = lik.rbf_k(x, lv, lg, b, white, jit)
    vn, pn, an = jax.jit(lik.native_nll_packed)(k, r)
    vx, px, ax = jax.jit(lik.xla_packed)(k, r)
    np.testing.assert_allclose(vx, vn, rtol=1e-12)
    np.testing.assert_allclose(px, pn, rtol=1e-9, atol=1e-9 * float(jnp.max(jnp.abs(pn))))
    np.testing.assert_array_equal(np.tril(pn, -1), np.tril(np.asarray(k), -1))  # K kept
    hyp = jnp.stack([jnp.exp(lv), jnp.exp(lg), b])
    dn, sn = jax.jit(lik.rbf_vjp_native)(pn, x, hyp)
    dx, sx = jax.jit(lik.rbf_vjp_xla)(pn, x, hyp)
    np.testing.assert_allclose(dx, dn, rtol=1e-9, atol=1e-9 * float(jnp.max(jnp.abs(dn))))
    np.testing.assert_allclose(sx, sn, rtol=1e-9)


@pytest.mark.skipif(not NATIVE_ON, reason="native kernel disabled")
def test_gp_nll_rbf_nonpositive_gives_nonfinite():
    from jaxlrl.latent.likelihood import gp_nll_rbf

    x, (lv, lg, b, _, jit), r = _rbf_case()
    white = jnp.float64(-10.0)  # K = RBF - 10 I: not positive definite
    v, g = jax.value_and_grad(gp_nll_rbf)(x, lv, lg, b, white, jit, r)
    assert not np.isfinite(v) and not np.isfinite(np.asarray(g)).all()


@pytest.mark.skipif(not NATIVE_ON, reason="native kernel disabled")
def test_obs_nll_takes_the_fused_route_only_where_native():
    from jaxlrl.latent.gplvm import obs_nll
    from jaxlrl.latent.kernels import RBFParams

    x, _, r = _rbf_case()
    ky = RBFParams(*(jnp.float64(v) for v in (0.3, -0.4, -2.0, 3.0)))

    def hlo(impl):
        f = jax.grad(lambda x: obs_nll(x, ky, None, r, bias=True, jitter=1e-8, impl=impl))
        return jax.jit(f).lower(x).as_text()

    assert "jaxlrl_rbf_vjp" in hlo("native") and "jaxlrl_rbf_vjp" in hlo("auto")
    assert "jaxlrl_rbf_vjp" not in hlo("lapack") and "jaxlrl_rbf_vjp" not in hlo("xla")
