"""Covariance functions with fused hand-written VJPs, and their named hyperparameters.

Kernels take unconstrained log-hyperparameters by name (:class:`RBFParams`,
:class:`DynParams`) and clamp them in one place (:func:`clamp_log`), so optimisers see plain
arrays and checkpoints store exactly what was optimised. The GP likelihood itself is in
:mod:`jaxlrl.latent.likelihood`.

Shape legend: ``N`` frames, ``M`` second point set, ``D`` observed channels, ``Q`` latent
dims.

References:
  Wang, Fleet & Hertzmann, "Gaussian Process Dynamical Models for Human Motion", TPAMI 2008
  (eqs. 8 and 11 for the kernels). Lawrence, "Probabilistic non-linear principal component
  analysis with Gaussian process latent variable models", JMLR 2005.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp

__all__ = [
    "RBFParams",
    "DynParams",
    "RBF_BOUNDS",
    "DYN_BOUNDS",
    "RBF_THETA0",
    "DYN_THETA0",
    "log_params",
    "clamp_log",
    "sqdist",
    "rbf_y",
    "dyn_kernel",
    "add_diagonal",
    "rbf_gram",
    "rbf_lin_gram",
]


class RBFParams(NamedTuple):
    """Log-hyperparameters of the observation kernel :func:`rbf_y` (each ``[]``)."""

    log_var: jax.Array  # log θ1, RBF variance
    log_gamma: jax.Array  # log θ2, inverse squared width
    log_bias: jax.Array  # log θ3, bias (used only with ``bias=True``)
    log_beta: jax.Array  # log θ4, noise precision


class DynParams(NamedTuple):
    """Log-hyperparameters of the dynamics kernel :func:`dyn_kernel` (each ``[]``)."""

    log_var: jax.Array  # log α1, RBF variance
    log_gamma: jax.Array  # log α2, inverse squared width
    log_lin: jax.Array  # log α3, linear weight
    log_beta: jax.Array  # log α4, noise precision


#: Clamp intervals ``(lo, hi)`` of the Y-kernel log-hyperparameters. The upper bound of
#: ``log β`` is the noise floor (noise variance ≥ 1e-6 in standardised units).
RBF_BOUNDS = RBFParams(
    log_var=(-9.0, 9.0),
    log_gamma=(-9.0, 9.0),
    log_bias=(-14.0, 5.0),
    log_beta=(-9.0, math.log(1e6)),
)
#: Clamp intervals of the dynamics-kernel log-hyperparameters.
DYN_BOUNDS = DynParams(
    log_var=(-9.0, 9.0), log_gamma=(-9.0, 9.0), log_lin=(-14.0, 9.0), log_beta=(-9.0, math.log(1e6))
)
#: Initial hyperparameter VALUES of a fit, by field (θ = exp of the field): θ = (1, 1, 1e-3,
#: 100), α = (1, 1, 0.1, 100); :func:`log_params` turns them into log-hyperparameters.
RBF_THETA0 = RBFParams(log_var=1.0, log_gamma=1.0, log_bias=1e-3, log_beta=100.0)
DYN_THETA0 = DynParams(log_var=1.0, log_gamma=1.0, log_lin=0.1, log_beta=100.0)


def log_params(theta, dtype):
    """The log-hyperparameters ``type(theta)`` (each ``[]``) of the values in ``theta``."""
    logs = jnp.log(jnp.asarray(tuple(theta), dtype))  # one vectorised log, as fits always did
    return type(theta)(*(logs[i] for i in range(len(theta))))


def clamp_log(params, bounds):
    """Clamps each named log-hyperparameter of ``params`` to its ``(lo, hi)`` in ``bounds``
    (a NamedTuple of the same type); returns the same type."""
    return type(params)(*(jnp.clip(v, lo, hi) for v, (lo, hi) in zip(params, bounds)))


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


def rbf_gram_bwd(res, g):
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


rbf_gram.defvjp(_rbf_gram_fwd, rbf_gram_bwd)


def _outer(x):
    """``x xᵀ`` ``[N, N]``; for ``Q ≤ 16`` a fused sum of per-dimension outer products."""
    if x.shape[1] > 16:
        return x @ x.T
    acc = jnp.zeros((x.shape[0], x.shape[0]), x.dtype)
    for i in range(x.shape[1]):
        acc = acc + x[:, i, None] * x[None, :, i]
    return acc


@jax.custom_vjp
def rbf_lin_gram(
    x: jax.Array, log_var: jax.Array, log_gamma: jax.Array, log_lin: jax.Array
) -> jax.Array:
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
    dx, d_log_var, d_log_gamma = rbf_gram_bwd((x, k_rbf, log_gamma), g)
    c = jnp.exp(log_lin)
    gx, gtx = g @ x, g.T @ x
    d_log_lin = c * jnp.sum(x * gx)
    return dx + c * (gx + gtx), d_log_var, d_log_gamma, d_log_lin


rbf_lin_gram.defvjp(_rbf_lin_gram_fwd, _rbf_lin_gram_bwd)


def rbf_y(xa: jax.Array, xb: jax.Array, ky: RBFParams, *, bias: bool, white: bool) -> jax.Array:
    """Observation kernel ``k_Y = θ1 exp(-θ2/2 ‖x−x'‖²) [+ θ3] [+ θ4⁻¹ δ]``.

    Args:
      xa: ``[N, Q]`` latent points.
      xb: ``[M, Q]`` latent points. Passing the same array as ``xa`` (``rbf_y(x, x, …)``)
        selects the Gram-matrix path with the fused VJP (:func:`rbf_gram`).
      ky: log-hyperparameters (θ1 variance, θ2 inverse squared width, θ3 bias, θ4 precision).
      bias: add the constant bias term θ3.
      white: add the white-noise diagonal θ4⁻¹ I (requires ``N == M``).

    Returns:
      ``[N, M]`` kernel matrix.

    References:
      Wang et al. 2008, eq. (8) (RBF + white); the bias term follows GPy/Lawrence's GPLVM.
    """
    p = clamp_log(ky, RBF_BOUNDS)
    if xb is xa:
        k = rbf_gram(xa, p.log_var, p.log_gamma)
    else:
        k = jnp.exp(p.log_var - 0.5 * jnp.exp(p.log_gamma) * sqdist(xa, xb))
    if bias:
        k = k + jnp.exp(p.log_bias)
    if white:
        k = add_diagonal(k, jnp.exp(-p.log_beta))
    return k


def dyn_kernel(xa: jax.Array, xb: jax.Array, kx: DynParams, *, white: bool) -> jax.Array:
    """Dynamics kernel ``k_X = α1 exp(-α2/2 ‖x−x'‖²) + α3 xᵀx' [+ α4⁻¹ δ]``.

    Args:
      xa: ``[N, Qi]`` dynamics inputs (``Qi = Q`` first order, ``2Q`` second order).
      xb: ``[M, Qi]`` (the same array as ``xa`` selects the fused-VJP Gram path).
      kx: log-hyperparameters (α1 variance, α2 inverse squared width, α3 linear, α4 precision).
      white: add ``α4⁻¹ I``.

    Returns:
      ``[N, M]`` kernel matrix.

    References:
      Wang et al. 2008, eq. (11) (linear + RBF). For second order the paper uses separate
      widths for ``x_{t-1}`` and ``x_{t-2}``; we use one width on the stacked input.
    """
    p = clamp_log(kx, DYN_BOUNDS)
    if xb is xa:
        k = rbf_lin_gram(xa, p.log_var, p.log_gamma, p.log_lin)
    else:
        k = jnp.exp(p.log_var - 0.5 * jnp.exp(p.log_gamma) * sqdist(xa, xb)) + jnp.exp(
            p.log_lin
        ) * (xa @ xb.T)
    if white:
        k = add_diagonal(k, jnp.exp(-p.log_beta))
    return k
