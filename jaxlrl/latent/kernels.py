"""Kernels and the Gaussian-process negative log-likelihood with a hand-written VJP.

Kernels take unconstrained log-hyperparameters and clamp them in one place
(:func:`clamp_log`), so optimisers see plain arrays and checkpoints store exactly what was
optimised.

Shape legend: ``N`` frames, ``M`` second point set, ``D`` observed channels, ``Q`` latent
dims.

References:
  Wang, Fleet & Hertzmann, "Gaussian Process Dynamical Models for Human Motion", TPAMI 2008
  (eqs. 8 and 11 for the kernels). Lawrence, "Probabilistic non-linear principal component
  analysis with Gaussian process latent variable models", JMLR 2005.
"""
from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np

from jaxlrl.latent import native
from jaxlrl.runtime import cpu_cores

__all__ = [
    "LOG_BOUNDS_Y",
    "LOG_BOUNDS_X",
    "clamp_log",
    "sqdist",
    "rbf_y",
    "dyn_kernel",
    "add_diagonal",
    "rbf_gram",
    "rbf_lin_gram",
    "gp_nll",
    "gp_nll_xla",
    "gp_nll_callback",
    "gp_nll_pair",
    "gp_nll_reference_autodiff",
]

#: Clamp intervals of the Y-kernel log-hyperparameters
#: ``(rbf variance, inverse squared width γ, bias, noise precision β)``. The upper bound of
#: ``log β`` is the noise floor (noise variance ≥ 1e-6 in standardised units).
LOG_BOUNDS_Y = ((-9.0, 9.0), (-9.0, 9.0), (-14.0, 5.0), (-9.0, math.log(1e6)))
#: Clamp intervals of the dynamics-kernel log-hyperparameters
#: ``(α1 rbf variance, α2 inverse squared width, α3 linear weight, α4 noise precision)``.
LOG_BOUNDS_X = ((-9.0, 9.0), (-9.0, 9.0), (-14.0, 9.0), (-9.0, math.log(1e6)))


def clamp_log(log_theta: jax.Array, bounds) -> jax.Array:
    """Clamps log-hyperparameters elementwise to ``bounds`` (sequence of ``(lo, hi)``)."""
    lo = jnp.asarray([b[0] for b in bounds], dtype=log_theta.dtype)
    hi = jnp.asarray([b[1] for b in bounds], dtype=log_theta.dtype)
    return jnp.clip(log_theta, lo, hi)


def sqdist(a: jax.Array, b: jax.Array) -> jax.Array:
    """Squared Euclidean distances ``[N, M]`` between rows of ``a [N, Q]`` and ``b [M, Q]``.

    For ``Q ≤ 16`` (latent spaces) the per-dimension differences are summed in one fused
    elementwise loop: exact (a zero diagonal for ``a is b``) and without an ``[N, M, Q]``
    intermediate, whose minor-axis reduction was 10× slower on CPU. Wider inputs (data
    space, ``D = 62``) use ``‖a‖² + ‖b‖² − 2abᵀ`` clamped at 0.
    """
    q = a.shape[1]
    if q <= 16:
        acc = jnp.zeros((a.shape[0], b.shape[0]), jnp.result_type(a, b))
        for i in range(q):
            diff = a[:, i, None] - b[None, :, i]
            acc = acc + diff * diff
        return acc
    sa, sb = jnp.sum(a * a, axis=1), jnp.sum(b * b, axis=1)
    return jnp.maximum(sa[:, None] + sb[None, :] - 2.0 * (a @ b.T), 0.0)


def add_diagonal(k: jax.Array, value: jax.Array | float) -> jax.Array:
    """``k + value·I`` for square ``k`` as an in-place diagonal update (no ``N×N`` identity)."""
    idx = jnp.arange(k.shape[0])
    return k.at[idx, idx].add(jnp.asarray(value, k.dtype))


@jax.custom_vjp
def rbf_gram(x: jax.Array, log_var: jax.Array, log_gamma: jax.Array) -> jax.Array:
    """RBF Gram matrix ``v exp(−γ/2 ‖x_i − x_j‖²)`` ``[N, N]`` with a fused hand-written VJP.

    Args:
      x: ``[N, Q]`` points.
      log_var: ``[]`` log variance ``v`` (already clamped by the caller).
      log_gamma: ``[]`` log inverse squared width ``γ``.

    The VJP of a cotangent ``G`` with ``H = G ∘ K``: ``∂/∂ log v = ΣH``,
    ``∂/∂ log γ = −γ/2 Σ H ∘ D²``, ``∂/∂x_i = −γ [(r_i + c_i) x_i − (H x)_i − (Hᵀx)_i]``
    (``r``/``c`` the row/column sums of ``H``): a few passes over ``N²`` numbers instead
    of autodiff's ``[N, N, Q]`` broadcasts. ``G`` need not be symmetric.
    """
    return jnp.exp(log_var - 0.5 * jnp.exp(log_gamma) * sqdist(x, x))


def _rbf_gram_fwd(x, log_var, log_gamma):
    k = rbf_gram(x, log_var, log_gamma)
    return k, (x, k, log_gamma)


def _rbf_gram_bwd(res, g):
    x, k, log_gamma = res
    gamma = jnp.exp(log_gamma)
    h = g * k
    rs, cs = jnp.sum(h, axis=1), jnp.sum(h, axis=0)
    hx = h @ x
    htx = h.T @ x
    sq = jnp.sum(x * x, axis=1)
    d_log_var = jnp.sum(rs)
    # Σ H∘D² = Σ_i (r_i + c_i)‖x_i‖² − 2 Σ_i x_i·(H x)_i
    d_log_gamma = -0.5 * gamma * (jnp.dot(rs + cs, sq) - 2.0 * jnp.sum(x * hx))
    dx = -gamma * ((rs + cs)[:, None] * x - hx - htx)
    return dx, d_log_var.astype(log_gamma.dtype), d_log_gamma


rbf_gram.defvjp(_rbf_gram_fwd, _rbf_gram_bwd)


def _outer(x):
    """``x xᵀ`` ``[N, N]``; for ``Q ≤ 16`` a fused sum of per-dimension outer products."""
    if x.shape[1] > 16:
        return x @ x.T
    acc = jnp.zeros((x.shape[0], x.shape[0]), x.dtype)
    for i in range(x.shape[1]):
        acc = acc + x[:, i, None] * x[None, :, i]
    return acc


@jax.custom_vjp
def rbf_lin_gram(x: jax.Array, log_var: jax.Array, log_gamma: jax.Array,
                 log_lin: jax.Array) -> jax.Array:
    """``v exp(−γ/2 ‖x_i − x_j‖²) + c x_iᵀx_j`` ``[N, N]`` (the dynamics kernel's Gram
    matrix) with a fused hand-written VJP: the RBF part as :func:`rbf_gram`, the linear
    part ``∂/∂ log c = c Σ_i x_i·(G x)_i`` and ``∂/∂x = c (G x + Gᵀx)``. Autodiff of the
    same formula measured 4× slower (its ``x xᵀ`` dot and transpose passes)."""
    return rbf_gram(x, log_var, log_gamma) + jnp.exp(log_lin) * _outer(x)


def _rbf_lin_gram_fwd(x, log_var, log_gamma, log_lin):
    k_rbf = rbf_gram(x, log_var, log_gamma)
    return k_rbf + jnp.exp(log_lin) * _outer(x), (x, k_rbf, log_gamma, log_lin)


def _rbf_lin_gram_bwd(res, g):
    x, k_rbf, log_gamma, log_lin = res
    dx, d_log_var, d_log_gamma = _rbf_gram_bwd((x, k_rbf, log_gamma), g)
    c = jnp.exp(log_lin)
    gx, gtx = g @ x, g.T @ x
    d_log_lin = c * jnp.sum(x * gx)
    return dx + c * (gx + gtx), d_log_var, d_log_gamma, d_log_lin


rbf_lin_gram.defvjp(_rbf_lin_gram_fwd, _rbf_lin_gram_bwd)


def rbf_y(
    xa: jax.Array, xb: jax.Array, log_ky: jax.Array, *, bias: bool, white: bool
) -> jax.Array:
    """Observation kernel ``k_Y = θ1 exp(-θ2/2 ‖x−x'‖²) [+ θ3] [+ θ4⁻¹ δ]``.

    Args:
      xa: ``[N, Q]`` latent points.
      xb: ``[M, Q]`` latent points. Passing the same array as ``xa`` (``rbf_y(x, x, …)``)
        selects the Gram-matrix path with the fused VJP (:func:`rbf_gram`).
      log_ky: ``[4]`` log of (variance θ1, inverse squared width θ2, bias θ3, precision θ4).
      bias: add the constant bias term θ3.
      white: add the white-noise diagonal θ4⁻¹ I (requires ``N == M``).

    Returns:
      ``[N, M]`` kernel matrix.

    References:
      Wang et al. 2008, eq. (8) (RBF + white); the bias term follows GPy/Lawrence's GPLVM.
    """
    ly = clamp_log(log_ky, LOG_BOUNDS_Y)
    if xb is xa:
        k = rbf_gram(xa, ly[0], ly[1])
    else:
        k = jnp.exp(ly[0] - 0.5 * jnp.exp(ly[1]) * sqdist(xa, xb))
    if bias:
        k = k + jnp.exp(ly[2])
    if white:
        k = add_diagonal(k, jnp.exp(-ly[3]))
    return k


def dyn_kernel(
    xa: jax.Array, xb: jax.Array, log_kx: jax.Array, *, white: bool
) -> jax.Array:
    """Dynamics kernel ``k_X = α1 exp(-α2/2 ‖x−x'‖²) + α3 xᵀx' [+ α4⁻¹ δ]``.

    Args:
      xa: ``[N, Qi]`` dynamics inputs (``Qi = Q`` first order, ``2Q`` second order).
      xb: ``[M, Qi]`` (the same array as ``xa`` selects the fused-VJP Gram path).
      log_kx: ``[4]`` log of (α1, α2, α3, α4).
      white: add ``α4⁻¹ I``.

    Returns:
      ``[N, M]`` kernel matrix.

    References:
      Wang et al. 2008, eq. (11) (linear + RBF). For second order the paper uses separate
      widths for ``x_{t-1}`` and ``x_{t-2}``; we use one width on the stacked input.
    """
    lx = clamp_log(log_kx, LOG_BOUNDS_X)
    if xb is xa:
        k = rbf_lin_gram(xa, lx[0], lx[1], lx[2])
    else:
        k = (jnp.exp(lx[0] - 0.5 * jnp.exp(lx[1]) * sqdist(xa, xb))
             + jnp.exp(lx[2]) * (xa @ xb.T))
    if white:
        k = add_diagonal(k, jnp.exp(-lx[3]))
    return k


# --- the GP likelihood --------------------------------------------------------------------
#
# Both implementations read K from its UPPER triangle only (LAPACK convention), so the exact
# gradient w.r.t. K is upper-triangular: ``2 G_ij`` above the diagonal, ``G_ii`` on it, where
# ``G = ½ (D K⁻¹ − K⁻¹RRᵀK⁻¹)`` is the symmetric gradient. Both carry the same information
# for a symmetric K (any kernel's Jacobian is symmetric), and the triangular form spares the
# CPU path a full N×N transpose.


def _const(n, d):
    return 0.5 * n * d * math.log(2 * math.pi)


def _lapack(names, arr, blas=False):
    import scipy.linalg  # a dependency of jax itself; imported lazily

    get = scipy.linalg.get_blas_funcs if blas else scipy.linalg.get_lapack_funcs
    return get(names, (arr,))


def _host_loop(fn, k, r, outs):
    """Applies ``fn(k2d, r2d)`` over leading batch axes (``vmap_method='broadcast_all'``);
    ``outs`` are the per-element result shapes (``ShapeDtypeStruct``)."""
    k, r = np.asarray(k), np.asarray(r)
    if k.ndim == 2:
        return fn(k, r)
    batch = k.shape[:-2]
    res = [np.empty(batch + o.shape, o.dtype) for o in outs]
    for idx in np.ndindex(*batch):
        for buf, val in zip(res, fn(k[idx], r[idx])):
            buf[idx] = val
    return tuple(res)


def _host_value(k, r):
    """LAPACK: ``potrf`` + ``potrs`` → NLL value (NaN when K is not positive definite)."""
    n, d = r.shape
    potrf, potrs = _lapack(("potrf", "potrs"), k)
    # k.T is the F-ordered view of K; potrf(lower) on it reads the upper triangle of K
    c, info = potrf(k.T, lower=1, clean=0)
    if info != 0:
        return (np.asarray(np.nan, k.dtype),)
    alpha, info = potrs(c, r, lower=1)
    logdet = 2.0 * np.sum(np.log(np.diagonal(c)))
    return (np.asarray(0.5 * d * logdet + 0.5 * np.sum(r * alpha) + _const(n, d), k.dtype),)


def _host_value_grad(k, r):
    """LAPACK/BLAS: ``potrf`` + ``potri`` (K⁻¹ from the factor in ⅔n³ flops) + ``symm`` +
    ``syrk`` → value, the upper-triangular K-gradient (C order; lower part unspecified) and
    ``α = K⁻¹R``."""
    n, d = r.shape
    potrf, potri = _lapack(("potrf", "potri"), k)
    symm, syrk = _lapack(("symm", "syrk"), k, blas=True)
    c, info = potrf(k.T, lower=1, clean=0)  # one copy of K (F order), factor in place
    if info != 0:
        nan = np.full((), np.nan, k.dtype)
        return nan, np.full(k.shape, np.nan, k.dtype), np.full(r.shape, np.nan, k.dtype)
    logdet = 2.0 * np.sum(np.log(np.diagonal(c)))
    kinv, info = potri(c, lower=1, overwrite_c=1)
    alpha = symm(1.0, kinv, r, side=0, lower=1)
    value = 0.5 * d * logdet + 0.5 * np.sum(r * alpha) + _const(n, d)
    # lower triangle ← D K⁻¹ − ααᵀ = 2G; then the diagonal halved to G_ii
    gk = syrk(-1.0, alpha, beta=float(d), c=kinv, lower=1, overwrite_c=1)
    diag = np.einsum("ii->i", gk)
    diag *= 0.5
    # F-ordered lower triangle == C-ordered upper triangle of the transpose view
    return np.asarray(value, k.dtype), gk.T, np.ascontiguousarray(alpha)


def _xla_factor(k):
    return jax.lax.linalg.cholesky(k.T, symmetrize_input=False)  # reads K's upper triangle


def _xla_value(k, r):
    n, d = r.shape
    chol = _xla_factor(k)
    alpha = jax.scipy.linalg.cho_solve((chol, True), r)
    logdet = 2.0 * jnp.sum(jnp.log(jnp.diagonal(chol)))
    return 0.5 * d * logdet + 0.5 * jnp.sum(r * alpha) + _const(n, d)


def _xla_value_grad(k, r):
    n, d = r.shape
    chol = _xla_factor(k)
    eye = jnp.eye(n, dtype=k.dtype)
    linv = jax.scipy.linalg.solve_triangular(chol, eye, lower=True)
    kinv = jax.scipy.linalg.solve_triangular(chol, linv, lower=True, trans=1)
    alpha = kinv @ r
    logdet = 2.0 * jnp.sum(jnp.log(jnp.diagonal(chol)))
    value = 0.5 * d * logdet + 0.5 * jnp.sum(r * alpha) + _const(n, d)
    m = d * kinv - alpha @ alpha.T
    gk = jnp.triu(m) - 0.5 * jnp.diag(jnp.diagonal(m))
    return value, gk, alpha


def _lapack_call(host_fn, outs, k, r):
    """``host_fn`` on the host through ``pure_callback``; under ``vmap`` the callback gets the
    whole batch and loops over it (:func:`_host_loop`)."""
    return jax.pure_callback(lambda k_, r_: _host_loop(host_fn, k_, r_, outs), outs, k, r,
                             vmap_method="broadcast_all")


def _result_shapes(k, r):
    """Shapes of ``(value, K-gradient, K⁻¹R)`` for one likelihood."""
    return (jax.ShapeDtypeStruct((), k.dtype), jax.ShapeDtypeStruct(k.shape, k.dtype),
            jax.ShapeDtypeStruct(r.shape, k.dtype))


def _native_call(target, k, r, threads):
    """The native FFI kernel (:mod:`jaxlrl.latent.native`): works in place on K's buffer
    (aliased to the gradient output, so XLA copies K only when it is still needed);
    ``threads`` OpenBLAS threads (0: OpenBLAS's setting)."""
    return jax.ffi.ffi_call(target, _result_shapes(k, r), vmap_method="broadcast_all",
                            input_output_aliases={0: 1})(k, r, blas_threads=np.int32(threads))


def _callback_value(k, r):
    (value,) = _lapack_call(_host_value, (jax.ShapeDtypeStruct((), k.dtype),), k, r)
    return value


def _callback_value_grad(k, r):
    value, gk, alpha = _lapack_call(_host_value_grad, _result_shapes(k, r), k, r)
    return value, jnp.triu(gk), alpha


def _gp_nll_bwd(res, g):
    gk, alpha = res  # gk is upper-triangular on every route
    return g * gk, g * alpha


def _fixed_route(value_fn, value_grad_fn):
    """A custom-VJP likelihood from a value function and a ``(value, triangular K-gradient,
    K⁻¹R)`` function. Each route is its own custom_vjp object: JAX caches traces per object,
    so a route chosen at trace time must never share one."""
    @jax.custom_vjp
    def nll(k, r):
        return value_fn(k, r)

    def fwd(k, r):
        value, gk, alpha = value_grad_fn(k, r)
        return value, (gk, alpha)

    nll.defvjp(fwd, _gp_nll_bwd)
    return nll


def _cpu_or_xla(cpu_fn, other_fn):
    return lambda *args: jax.lax.platform_dependent(*args, cpu=cpu_fn, default=other_fn)


@functools.cache
def _native_route(threads: int):
    """The native route with ``threads`` BLAS threads, one custom_vjp object per setting."""
    def value(k, r):
        return _native_call(native.TARGET_VALUE, k, r, threads)[0]

    def value_grad(k, r):
        return _native_call(native.TARGET_VALUE_GRAD, k, r, threads)  # triangular

    return _fixed_route(_cpu_or_xla(value, _xla_value), _cpu_or_xla(value_grad, _xla_value_grad))


_gp_nll_host = _fixed_route(_cpu_or_xla(_callback_value, _xla_value),
                            _cpu_or_xla(_callback_value_grad, _xla_value_grad))
_gp_nll_xla = _fixed_route(_xla_value, _xla_value_grad)
_gp_nll_callback = _fixed_route(_callback_value, _callback_value_grad)


def _check_gp_inputs(k, r):
    if k.ndim != 2 or k.shape[0] != k.shape[1] or r.ndim != 2 or r.shape[0] != k.shape[0]:
        raise ValueError(f"gp_nll expects K [N, N] and R [N, D], got {k.shape} and {r.shape}")
    dt = jnp.result_type(k, r)
    if not jnp.issubdtype(dt, jnp.floating):
        dt = jnp.result_type(float)
    return jnp.asarray(k, dt), jnp.asarray(r, dt)


def gp_nll(k: jax.Array, r: jax.Array) -> jax.Array:
    """Gaussian-process negative log-likelihood of ``D`` independent columns.

    ``L = D/2 ln|K| + 1/2 tr(K⁻¹ R Rᵀ) + N D/2 ln 2π``.

    ``K`` is read from its upper triangle (as LAPACK does), so ``jax.grad`` w.r.t. ``K`` is
    upper-triangular: ``2 G_ij`` above the diagonal and ``G_ii`` on it, with the symmetric
    gradient ``G = ½ (D K⁻¹ − K⁻¹ R Rᵀ K⁻¹)``; through any kernel function (whose Jacobian
    is symmetric) this gives exactly the gradient ``G`` would. ``∂L/∂R = K⁻¹ R``.

    On CPU the value and gradient come from the native XLA FFI kernel
    (:mod:`jaxlrl.latent.native`, built on first use): in place on XLA's buffers, a
    recursive blocked Cholesky, triangular inverse and ``WᵀW`` (K⁻¹ in n³ flops, mostly in
    BLAS-3 ``syrk``/``trmm``) + ``symm`` + ``syrk`` over SciPy's OpenBLAS, with no Python
    and no copy of K. Where it cannot be built, SciPy's LAPACK ``potrf`` + ``potri`` run
    through ``jax.pure_callback`` (:func:`gp_nll_callback`, 1.1–1.5× slower at N = 1200). XLA itself
    has no ``potri`` and its float64 matmul is ~4× slower than BLAS on these CPUs, so the
    pure-XLA route (Cholesky + two triangular solves against I, :func:`gp_nll_xla`) is used
    only on other platforms (GPU). A failed Cholesky gives a non-finite value and gradient
    (callers test ``isfinite``).

    Args:
      k: ``[N, N]`` symmetric positive-definite kernel matrix.
      r: ``[N, D]`` targets (``Y W`` for the observation model, ``X_out`` for dynamics).

    Returns:
      Scalar.

    References:
      Wang et al. 2008, eqs. (7) and (10); Lawrence 2005, eq. (6) and its gradient.
    """
    k, r = _check_gp_inputs(k, r)
    if k.dtype == np.float64 and native.active():  # decided at trace time
        return _native_route(native.current_blas_threads())(k, r)
    return _gp_nll_host(k, r)


@functools.cache
def _pair_route(threads: int, parallel: bool):
    """Two likelihoods in one native call (side by side when ``parallel``); one custom_vjp
    object per setting. Other platforms: the XLA route twice."""
    def call(target, k1, r1, k2, r2):
        outs = _result_shapes(k1, r1) + _result_shapes(k2, r2)
        return jax.ffi.ffi_call(target, outs, vmap_method="broadcast_all",
                                input_output_aliases={0: 1, 2: 4})(
            k1, r1, k2, r2, blas_threads=np.int32(threads), parallel=np.int32(parallel))

    def value_cpu(k1, r1, k2, r2):
        out = call(native.TARGET_PAIR_VALUE, k1, r1, k2, r2)
        return out[0], out[3]

    def value_xla(k1, r1, k2, r2):
        return _xla_value(k1, r1), _xla_value(k2, r2)

    def value_grad_xla(k1, r1, k2, r2):
        return _xla_value_grad(k1, r1) + _xla_value_grad(k2, r2)

    @jax.custom_vjp
    def pair(k1, r1, k2, r2):
        return _cpu_or_xla(value_cpu, value_xla)(k1, r1, k2, r2)

    def fwd(k1, r1, k2, r2):
        v1, g1, a1, v2, g2, a2 = _cpu_or_xla(
            lambda *a: call(native.TARGET_PAIR_VALUE_GRAD, *a), value_grad_xla)(k1, r1, k2, r2)
        return (v1, v2), (g1, a1, g2, a2)

    def bwd(res, cot):
        return _gp_nll_bwd(res[:2], cot[0]) + _gp_nll_bwd(res[2:], cot[1])

    pair.defvjp(fwd, bwd)
    return pair


def gp_nll_pair(k1: jax.Array, r1: jax.Array, k2: jax.Array,
                r2: jax.Array) -> tuple[jax.Array, jax.Array]:
    """``(gp_nll(k1, r1), gp_nll(k2, r2))`` — two independent likelihoods (the GPDM's
    observation and dynamics terms) with the same values and gradients.

    On CPU with the native kernel both run in one call, side by side on their own threads
    with half the cores' BLAS threads each (OpenBLAS's two-thread calls at N ≈ 1200 reach
    only ~1.2× one thread, so this beats one after the other). Inside sharded restarts
    (:func:`jaxlrl.latent.native.blas_threads` set) they run one after the other.
    """
    k1, r1 = _check_gp_inputs(k1, r1)
    k2, r2 = _check_gp_inputs(k2, r2)
    if k1.dtype == np.float64 and k2.dtype == np.float64 and native.active():
        threads = native.current_blas_threads()
        parallel = threads == 0
        if parallel:
            threads = max(1, cpu_cores() // 2)
        return _pair_route(threads, parallel)(k1, r1, k2, r2)
    return gp_nll(k1, r1), gp_nll(k2, r2)


def gp_nll_xla(k: jax.Array, r: jax.Array) -> jax.Array:
    """:func:`gp_nll` forced onto the pure-XLA route on every platform (same VJP form); for
    tests and benchmarks that compare the routes."""
    return _gp_nll_xla(*_check_gp_inputs(k, r))


def gp_nll_callback(k: jax.Array, r: jax.Array) -> jax.Array:
    """:func:`gp_nll` forced onto the host-callback route (``jax.pure_callback`` to SciPy's
    LAPACK; the CPU fallback when the native kernel cannot be built). Same VJP form."""
    return _gp_nll_callback(*_check_gp_inputs(k, r))


def gp_nll_reference_autodiff(k: jax.Array, r: jax.Array) -> jax.Array:
    """Same value as :func:`gp_nll`, differentiated by autodiff through the Cholesky."""
    n, d = r.shape
    chol = jnp.linalg.cholesky(k)
    alpha = jax.scipy.linalg.cho_solve((chol, True), r)
    logdet = 2.0 * jnp.sum(jnp.log(jnp.diagonal(chol)))
    return 0.5 * d * logdet + 0.5 * jnp.sum(r * alpha) + 0.5 * n * d * math.log(2 * math.pi)
