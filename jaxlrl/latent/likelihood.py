"""The Gaussian-process negative log-likelihood, once per route, with a hand-written VJP.

``L = D/2 ln|K| + 1/2 tr(K⁻¹ R Rᵀ) + N D/2 ln 2π`` is evaluated by one of three routes,
chosen by an explicit static argument (``impl``, part of jit's cache key):

* ``"native"``: the XLA FFI kernel of :mod:`jaxlrl.latent.native` (CPU, float64): in place
  on XLA's buffers, recursive blocked Cholesky, triangular inverse and ``WᵀW`` (K⁻¹ in n³
  flops, mostly BLAS-3) + ``symm`` + ``syrk`` over SciPy's OpenBLAS; no Python, no copy of K.
* ``"lapack"``: SciPy's LAPACK ``potrf`` + ``potri`` through ``jax.pure_callback`` (the CPU
  fallback where the native kernel cannot be built; 1.1–1.5× slower at N = 1200).
* ``"xla"``: Cholesky + two triangular solves against I in XLA (GPU; on CPU XLA has no
  ``potri`` and its float64 matmul is ~4× slower than BLAS).

``"auto"`` is ``"native"`` where the kernel is loaded, else ``"lapack"``; both CPU routes
fall back to ``"xla"`` off CPU through ``jax.lax.platform_dependent``. Every route reads K
from its UPPER triangle only (LAPACK convention), so the exact gradient w.r.t. K is
upper-triangular: ``2 G_ij`` above the diagonal, ``G_ii`` on it, where
``G = ½ (D K⁻¹ − K⁻¹RRᵀK⁻¹)`` is the symmetric gradient; through any kernel function (whose
Jacobian is symmetric) this gives exactly the gradient ``G`` would. ``∂L/∂R = K⁻¹ R``.

:func:`gp_nll_rbf` is the same likelihood of the RBF kernel matrix with the kernel fused in
(what the GPLVM's observation term takes on the native route): the native call leaves K in
the triangle of its buffer it never writes, beside ``2G`` in the other, and the kernel's VJP
reads both in one native pass, so XLA keeps no copy of K and runs no ``N²`` passes of its
own for the gradient.

BLAS threads are the host's business: :func:`blas_threads` (a ``threadpoolctl`` context)
sets OpenBLAS's process-wide count around the host calls that need another one and puts
it back; the kernels never touch it.

Shape legend: ``N`` frames, ``D`` columns (channels or latent dims).

References:
  Wang, Fleet & Hertzmann 2008, eqs. (7) and (10); Lawrence 2005, eq. (6) and its gradient.
"""

from __future__ import annotations

import contextlib
import math

import jax
import jax.numpy as jnp
import numpy as np
import scipy.linalg
from threadpoolctl import threadpool_limits

from jaxlrl.errors import JaxlrlError
from jaxlrl.latent import native
from jaxlrl.latent.kernels import add_diagonal, rbf_gram, rbf_gram_bwd
from jaxlrl.runtime import cpu_cores

__all__ = [
    "IMPLS",
    "resolve_impl",
    "host_impl",
    "gp_nll",
    "gp_nll_pair",
    "gp_nll_pair_parts",
    "gp_nll_rbf",
    "fused_rbf_route",
    "gp_nll_reference_autodiff",
    "blas_threads",
    "pair_blas_threads",
]

#: Values of ``impl``: ``"auto"`` and the three routes.
IMPLS = ("auto", "native", "lapack", "xla")


def resolve_impl(impl: str, dtype, *, native_available: bool) -> str:
    """The route (``"native" | "lapack" | "xla"``) that ``impl`` names for ``dtype`` (pure).

    ``"auto"``: ``"native"`` when the kernel is available, else ``"lapack"``. The native
    kernel is float64 only; other dtypes take ``"lapack"``.

    Raises:
      JaxlrlError: unknown ``impl``, or ``"native"`` when the kernel is not available.
    """
    if impl not in IMPLS:
        raise JaxlrlError(
            f"unknown likelihood route {impl!r}; expected one of {IMPLS}", field="likelihood"
        )
    if impl == "native" and not native_available:
        raise JaxlrlError(
            f"likelihood route 'native' asked for, but the native kernel is "
            f"unavailable ({native.status()})",
            field="likelihood",
        )
    if impl == "auto":
        impl = "native" if native_available else "lapack"
    if impl == "native" and np.dtype(dtype) != np.float64:
        return "lapack"
    return impl


def host_impl(impl: str = "auto") -> str:
    """On the host, outside any trace: loads the native kernel if ``impl`` may use it and
    returns the float64 route (``resolve_impl``). Fits resolve their route through this."""
    available = impl in ("auto", "native") and native.load() is not None
    return resolve_impl(impl, np.float64, native_available=available)


def _native_available(impl: str) -> bool:
    # only "auto"/"native" consult the (cached) loader; fits resolve their route on the
    # host first (host_impl), so inside their traces this is a cache hit
    return impl in ("auto", "native") and native.load() is not None


@contextlib.contextmanager
def blas_threads(n: int | None):
    """Within the block, OpenBLAS (SciPy's, NumPy's) runs on ``n`` threads; the previous
    counts are restored on exit. ``None``: leave the count alone. Host side only: the count
    is process-wide, so it is set around the host calls that run the kernels."""
    if n is None:
        yield
        return
    with threadpool_limits(limits=int(n), user_api="blas"):
        yield


def pair_blas_threads() -> int:
    """BLAS threads of each likelihood of a side-by-side :func:`gp_nll_pair`: half the cores."""
    return max(1, cpu_cores() // 2)


# --- one implementation per route: (value, triangular K-gradient, K⁻¹R) ------------------


def _const(n, d):
    return 0.5 * n * d * math.log(2 * math.pi)


def _result_shapes(k, r):
    """Shapes of ``(value, K-gradient, K⁻¹R)`` for one likelihood."""
    return (
        jax.ShapeDtypeStruct((), k.dtype),
        jax.ShapeDtypeStruct(k.shape, k.dtype),
        jax.ShapeDtypeStruct(r.shape, k.dtype),
    )


def _lapack_host(k, r, grad):
    """LAPACK/BLAS on the host: ``potrf`` (+ ``potri`` K⁻¹ from the factor, ``symm``, ``syrk``
    for the gradient). Returns ``(value,)`` or ``(value, upper-triangular K-gradient (lower
    part unspecified), α = K⁻¹R)``; NaNs when K is not positive definite."""
    n, d = r.shape
    potrf, potrs, potri = scipy.linalg.get_lapack_funcs(("potrf", "potrs", "potri"), (k,))
    c, info = potrf(k.T, lower=1, clean=0)  # k.T is K F-ordered: reads K's upper triangle
    if info != 0:
        nan = np.full((), np.nan, k.dtype)
        return (
            (nan, np.full(k.shape, np.nan, k.dtype), np.full(r.shape, np.nan, k.dtype))
            if grad
            else (nan,)
        )
    logdet = 2.0 * np.sum(np.log(np.diagonal(c)))
    if not grad:
        alpha, info = potrs(c, r, lower=1)
        return (np.asarray(0.5 * d * logdet + 0.5 * np.sum(r * alpha) + _const(n, d), k.dtype),)
    symm, syrk = scipy.linalg.get_blas_funcs(("symm", "syrk"), (k,))
    kinv, info = potri(c, lower=1, overwrite_c=1)
    alpha = symm(1.0, kinv, r, side=0, lower=1)
    value = 0.5 * d * logdet + 0.5 * np.sum(r * alpha) + _const(n, d)
    # lower triangle ← D K⁻¹ − ααᵀ = 2G; then the diagonal halved to G_ii
    gk = syrk(-1.0, alpha, beta=float(d), c=kinv, lower=1, overwrite_c=1)
    diag = np.einsum("ii->i", gk)
    diag *= 0.5
    # F-ordered lower triangle == C-ordered upper triangle of the transpose view
    return np.asarray(value, k.dtype), gk.T, np.ascontiguousarray(alpha)


def _lapack_batched(k, r, grad, outs):
    """:func:`_lapack_host` over leading batch axes (``vmap_method='broadcast_all'``)."""
    k, r = np.asarray(k), np.asarray(r)
    if k.ndim == 2:
        return _lapack_host(k, r, grad)
    res = [np.empty(k.shape[:-2] + o.shape, o.dtype) for o in outs]
    for idx in np.ndindex(*k.shape[:-2]):
        for buf, val in zip(res, _lapack_host(k[idx], r[idx], grad)):
            buf[idx] = val
    return tuple(res)


def _lapack(k, r, grad):
    outs = _result_shapes(k, r) if grad else _result_shapes(k, r)[:1]
    res = jax.pure_callback(
        lambda k_, r_: _lapack_batched(k_, r_, grad, outs), outs, k, r, vmap_method="broadcast_all"
    )
    return (res[0], jnp.triu(res[1]), res[2]) if grad else res


def native_nll(k, r, grad):
    """The FFI kernel, in place on K's buffer (aliased to the gradient output, so XLA copies
    K only when it is still needed); its gradient is exactly triangular."""
    target = native.TARGET_VALUE_GRAD if grad else native.TARGET_VALUE
    out = jax.ffi.ffi_call(
        target, _result_shapes(k, r), vmap_method="broadcast_all", input_output_aliases={0: 1}
    )(k, r)
    return tuple(out) if grad else (out[0],)


def _xla(k, r, grad):
    n, d = r.shape
    chol = jax.lax.linalg.cholesky(k.T, symmetrize_input=False)  # reads K's upper triangle
    logdet = 2.0 * jnp.sum(jnp.log(jnp.diagonal(chol)))
    if not grad:
        alpha = jax.scipy.linalg.cho_solve((chol, True), r)
        return (0.5 * d * logdet + 0.5 * jnp.sum(r * alpha) + _const(n, d),)
    eye = jnp.eye(n, dtype=k.dtype)
    linv = jax.scipy.linalg.solve_triangular(chol, eye, lower=True)
    kinv = jax.scipy.linalg.solve_triangular(chol, linv, lower=True, trans=1)
    alpha = kinv @ r
    value = 0.5 * d * logdet + 0.5 * jnp.sum(r * alpha) + _const(n, d)
    m = d * kinv - alpha @ alpha.T
    gk = jnp.triu(m) - 0.5 * jnp.diag(jnp.diagonal(m))
    return value, gk, alpha


def _on_cpu(cpu_fn):
    """``cpu_fn`` on CPU, the XLA route elsewhere (decided by the platform, not the host)."""
    return lambda k, r, grad: jax.lax.platform_dependent(
        k, r, cpu=lambda k, r: cpu_fn(k, r, grad), default=lambda k, r: _xla(k, r, grad)
    )


def _with_vjp(route):
    """A custom-VJP likelihood from ``route(k, r, grad)``; one object per route."""

    @jax.custom_vjp
    def nll(k, r):
        return route(k, r, False)[0]

    def fwd(k, r):
        value, gk, alpha = route(k, r, True)
        return value, (gk, alpha)

    def bwd(res, g):
        gk, alpha = res  # gk is upper-triangular on every route
        return g * gk, g * alpha

    nll.defvjp(fwd, bwd)
    return nll


#: ``route(k, r, grad)`` of each route (constant).
_RAW = {"native": _on_cpu(native_nll), "lapack": _on_cpu(_lapack), "xla": _xla}
#: The likelihood of each route (constant).
_ROUTES = {name: _with_vjp(route) for name, route in _RAW.items()}


def _check_gp_inputs(k, r):
    k, r = jnp.asarray(k), jnp.asarray(r)
    if k.ndim != 2 or k.shape[0] != k.shape[1]:
        raise JaxlrlError(f"gp_nll expects a square K [N, N], got shape {k.shape}", field="K")
    if r.ndim != 2 or r.shape[0] != k.shape[0]:
        raise JaxlrlError(
            f"gp_nll expects R [N, D] with N = {k.shape[0]} rows (those of K), got shape {r.shape}",
            field="R",
        )
    dt = jnp.result_type(k, r)
    if not jnp.issubdtype(dt, jnp.floating):
        dt = jnp.result_type(float)
    return k.astype(dt), r.astype(dt)


def gp_nll(k: jax.typing.ArrayLike, r: jax.typing.ArrayLike, *, impl: str = "auto") -> jax.Array:
    """Gaussian-process negative log-likelihood of ``D`` independent columns.

    ``L = D/2 ln|K| + 1/2 tr(K⁻¹ R Rᵀ) + N D/2 ln 2π``, ``K`` read from its upper triangle
    (see the module docstring for the gradient's triangular form and the routes). A failed
    Cholesky gives a non-finite value and gradient (callers test ``isfinite``).

    Args:
      k: ``[N, N]`` symmetric positive-definite kernel matrix.
      r: ``[N, D]`` targets (``Y W`` for the observation model, ``X_out`` for dynamics).
      impl: ``"auto" | "native" | "lapack" | "xla"`` (static). ``"auto"`` and ``"native"``
        load the native kernel on first use; call :func:`host_impl` on the host first to
        keep that out of a trace (fits do).

    Returns:
      Scalar.

    References:
      Wang et al. 2008, eqs. (7) and (10); Lawrence 2005, eq. (6) and its gradient.
    """
    k, r = _check_gp_inputs(k, r)
    return _ROUTES[resolve_impl(impl, k.dtype, native_available=_native_available(impl))](k, r)


def rbf_k(x, log_var, log_gamma, bias, white, jitter):
    """``K = v exp(−γ/2 D²) + b + (white + jitter) I`` with the operations (and so the
    rounding) of :func:`jaxlrl.latent.gplvm.obs_parts` (``b = 0`` adds exactly nothing)."""
    k = rbf_gram(x, log_var, log_gamma) + bias
    return add_diagonal(add_diagonal(k, white), jitter)


def native_nll_packed(k, r):
    """The native likelihood leaving K's buffer packed: ``2G`` on and above the diagonal
    (row-major), K itself below it (``gp_ffi.cc``: GpElement with ``packed``)."""
    out = jax.ffi.ffi_call(
        native.TARGET_VALUE_GRAD_PACKED,
        _result_shapes(k, r),
        vmap_method="broadcast_all",
        input_output_aliases={0: 1},
    )(k, r)
    return tuple(out)


def xla_packed(k, r):
    value, gk, alpha = _xla(k, r, True)
    return value, gk + jnp.diag(jnp.diagonal(gk)) + jnp.tril(k, -1), alpha


def rbf_vjp_native(packed, x, hyp):
    n, q = x.shape
    dt = x.dtype
    return jax.ffi.ffi_call(
        native.TARGET_RBF_VJP,
        (jax.ShapeDtypeStruct((n, q), dt), jax.ShapeDtypeStruct((4,), dt)),
        vmap_method="broadcast_all",
    )(packed, x, hyp)


def rbf_vjp_xla(packed, x, hyp):
    """The same sums as the native ``jaxlrl_rbf_vjp`` from the packed buffer, in XLA."""
    v, gamma = hyp[0], hyp[1]
    gk = jnp.triu(packed) - 0.5 * jnp.diag(jnp.diagonal(packed))  # 2G above, G_ii on
    k_rbf = rbf_gram(x, jnp.log(v), jnp.log(gamma))
    dx, d_log_var, d_log_gamma = rbf_gram_bwd((x, k_rbf, jnp.log(gamma)), gk)
    return dx, jnp.stack([d_log_var, d_log_gamma, jnp.sum(gk), jnp.trace(gk)])


def gp_nll_rbf(x, log_var, log_gamma, bias, white, jitter, r) -> jax.Array:
    """``gp_nll(K, R)`` of the RBF kernel matrix ``K = v exp(−γ/2 ‖x_i − x_j‖²) + b +
    (white + jitter) I`` (``v = e^log_var``, ``γ = e^log_gamma``), the kernel and the
    likelihood fused: on CPU with the native kernel, the backward pass reads the gradient
    ``2G`` and K from one ``N×N`` buffer (the likelihood call leaves K in the triangle it
    never writes) in one pass (``jaxlrl_rbf_vjp``), where the unfused composition keeps a copy
    of K for the kernel's VJP and runs six ``N²`` passes in XLA. Same value and gradient
    (up to rounding in the sums' order) as :func:`gp_nll` of
    :func:`jaxlrl.latent.kernels.rbf_gram` ``+ b`` plus the diagonal.

    Args:
      x: ``[N, Q]`` latents (``Q ≤ 16``).
      log_var, log_gamma: ``[]`` (already clamped).
      bias, white, jitter: ``[]`` bias and the two diagonal terms.
      r: ``[N, D]`` targets.

    Returns:
      Scalar.

    References:
      Lawrence 2005, eq. (6) and its gradient; Wang et al. 2008, eq. (8).

    Raises:
      JaxlrlError: the native kernel is not available (use :func:`gp_nll` then).
    """
    if native.load() is None:
        raise JaxlrlError(
            f"gp_nll_rbf needs the native kernel ({native.status()})", field="likelihood"
        )
    return _gp_nll_rbf(x, log_var, log_gamma, bias, white, jitter, r)


@jax.custom_vjp
def _gp_nll_rbf(x, log_var, log_gamma, bias, white, jitter, r):
    return _ROUTES["native"](rbf_k(x, log_var, log_gamma, bias, white, jitter), r)


def _gp_nll_rbf_fwd(x, log_var, log_gamma, bias, white, jitter, r):
    k = rbf_k(x, log_var, log_gamma, bias, white, jitter)
    value, packed, alpha = jax.lax.platform_dependent(
        k, r, cpu=native_nll_packed, default=xla_packed
    )
    return value, (x, log_var, log_gamma, bias, packed, alpha)


def _gp_nll_rbf_bwd(res, g):
    x, log_var, log_gamma, bias, packed, alpha = res
    hyp = jnp.stack([jnp.exp(log_var), jnp.exp(log_gamma), bias]).astype(x.dtype)
    dx, sums = jax.lax.platform_dependent(packed, x, hyp, cpu=rbf_vjp_native, default=rbf_vjp_xla)
    return g * dx, g * sums[0], g * sums[1], g * sums[2], g * sums[3], g * sums[3], g * alpha


_gp_nll_rbf.defvjp(_gp_nll_rbf_fwd, _gp_nll_rbf_bwd)


def fused_rbf_route(impl: str, dtype, q: int) -> bool:
    """Whether :func:`jaxlrl.latent.gplvm.obs_nll` takes :func:`gp_nll_rbf` for route
    ``impl``: the route resolves to ``"native"`` (float64, kernel loaded) and ``Q ≤ 16``."""
    route = resolve_impl(impl, dtype, native_available=_native_available(impl))
    return route == "native" and q <= 16


def _pair_both(parallel: bool, grad: bool):
    """``(k1, r1, k2, r2) -> outputs`` of the native pair kernel (``(v1, v2)``, or with
    ``grad`` ``(v1, gk1, α1, v2, gk2, α2)``) on CPU, the XLA route twice elsewhere."""

    def call(target, k1, r1, k2, r2):
        outs = _result_shapes(k1, r1) + _result_shapes(k2, r2)
        return jax.ffi.ffi_call(
            target, outs, vmap_method="broadcast_all", input_output_aliases={0: 1, 2: 4}
        )(k1, r1, k2, r2, parallel=np.int32(parallel))

    def cpu(k1, r1, k2, r2):
        out = call(
            native.TARGET_PAIR_VALUE_GRAD if grad else native.TARGET_PAIR_VALUE, k1, r1, k2, r2
        )
        return tuple(out) if grad else (out[0], out[3])

    def other(k1, r1, k2, r2):
        if grad:
            return _xla(k1, r1, True) + _xla(k2, r2, True)
        return _xla(k1, r1, False) + _xla(k2, r2, False)

    return lambda *a: jax.lax.platform_dependent(*a, cpu=cpu, default=other)


def _pair_route(parallel: bool):
    """Two likelihoods in one native call (side by side on two threads when ``parallel``);
    one custom_vjp object per setting. Other platforms: the XLA route twice."""

    @jax.custom_vjp
    def pair(k1, r1, k2, r2):
        return _pair_both(parallel, False)(k1, r1, k2, r2)

    def fwd(k1, r1, k2, r2):
        v1, g1, a1, v2, g2, a2 = _pair_both(parallel, True)(k1, r1, k2, r2)
        return (v1, v2), (g1, a1, g2, a2)

    def bwd(res, cot):
        g1, a1, g2, a2 = res
        return cot[0] * g1, cot[0] * a1, cot[1] * g2, cot[1] * a2

    pair.defvjp(fwd, bwd)
    return pair


#: The native pair kernel, side by side (``True``) or one after the other (constant).
_PAIRS = {True: _pair_route(True), False: _pair_route(False)}


def gp_nll_pair(
    k1: jax.typing.ArrayLike,
    r1: jax.typing.ArrayLike,
    k2: jax.typing.ArrayLike,
    r2: jax.typing.ArrayLike,
    *,
    impl: str = "auto",
    side_by_side: bool = True,
) -> tuple[jax.Array, jax.Array]:
    """``(gp_nll(k1, r1), gp_nll(k2, r2))`` — two independent likelihoods (the GPDM's
    observation and dynamics terms) with the same values and gradients.

    On the native route both run in one call: ``side_by_side`` (static) on two threads —
    run it under ``blas_threads(pair_blas_threads())`` (OpenBLAS's two-thread calls at
    N ≈ 1200 reach only ~1.2× one thread, so this beats one after the other) — else one
    after the other (inside restarts sharded over devices). Other routes: :func:`gp_nll`
    twice.
    """
    k1, r1 = _check_gp_inputs(k1, r1)
    k2, r2 = _check_gp_inputs(k2, r2)
    route = resolve_impl(impl, k1.dtype, native_available=_native_available(impl))
    if route == "native" and k2.dtype == k1.dtype:
        return _PAIRS[bool(side_by_side)](k1, r1, k2, r2)
    return gp_nll(k1, r1, impl=route), gp_nll(k2, r2, impl=route)


def gp_nll_pair_parts(k1, r1, k2, r2, *, impl: str = "auto", side_by_side: bool = True):
    """The raw outputs of the two likelihoods of :func:`gp_nll_pair`, not differentiable:
    ``(v1, gk1, α1, v2, gk2, α2)`` with each value, its upper-triangular K-gradient (the
    module docstring's form) and ``α = K⁻¹R``. For objectives that build their own VJP
    from them (the GPDM's closed-form channel scales, :mod:`jaxlrl.latent.gpdm`)."""
    k1, r1 = _check_gp_inputs(k1, r1)
    k2, r2 = _check_gp_inputs(k2, r2)
    route = resolve_impl(impl, k1.dtype, native_available=_native_available(impl))
    if route == "native" and k2.dtype == k1.dtype:
        return tuple(_pair_both(bool(side_by_side), True)(k1, r1, k2, r2))
    return tuple(_RAW[route](k1, r1, True)) + tuple(_RAW[route](k2, r2, True))


def gp_nll_reference_autodiff(k: jax.Array, r: jax.Array) -> jax.Array:
    """Same value as :func:`gp_nll`, differentiated by autodiff through the Cholesky."""
    n, d = r.shape
    chol = jnp.linalg.cholesky(k)
    alpha = jax.scipy.linalg.cho_solve((chol, True), r)
    logdet = 2.0 * jnp.sum(jnp.log(jnp.diagonal(chol)))
    return 0.5 * d * logdet + 0.5 * jnp.sum(r * alpha) + 0.5 * n * d * math.log(2 * math.pi)
