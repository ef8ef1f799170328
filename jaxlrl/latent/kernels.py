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

import math

import jax
import jax.numpy as jnp

__all__ = [
    "LOG_BOUNDS_Y",
    "LOG_BOUNDS_X",
    "clamp_log",
    "sqdist",
    "rbf_y",
    "dyn_kernel",
    "gp_nll",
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
    """Squared Euclidean distances ``[N, M]`` between rows of ``a [N, Q]`` and ``b [M, Q]``."""
    d = a[:, None, :] - b[None, :, :]
    return jnp.sum(d * d, axis=-1)


def rbf_y(
    xa: jax.Array, xb: jax.Array, log_ky: jax.Array, *, bias: bool, white: bool
) -> jax.Array:
    """Observation kernel ``k_Y = θ1 exp(-θ2/2 ‖x−x'‖²) [+ θ3] [+ θ4⁻¹ δ]``.

    Args:
      xa: ``[N, Q]`` latent points.
      xb: ``[M, Q]`` latent points (``white`` requires ``xb is xa`` semantically, ``N == M``).
      log_ky: ``[4]`` log of (variance θ1, inverse squared width θ2, bias θ3, precision θ4).
      bias: add the constant bias term θ3.
      white: add the white-noise diagonal θ4⁻¹ I.

    Returns:
      ``[N, M]`` kernel matrix.

    References:
      Wang et al. 2008, eq. (8) (RBF + white); the bias term follows GPy/Lawrence's GPLVM.
    """
    lt = jnp.exp(clamp_log(log_ky, LOG_BOUNDS_Y))
    k = lt[0] * jnp.exp(-0.5 * lt[1] * sqdist(xa, xb))
    if bias:
        k = k + lt[2]
    if white:
        k = k + jnp.eye(xa.shape[0], dtype=k.dtype) / lt[3]
    return k


def dyn_kernel(
    xa: jax.Array, xb: jax.Array, log_kx: jax.Array, *, white: bool
) -> jax.Array:
    """Dynamics kernel ``k_X = α1 exp(-α2/2 ‖x−x'‖²) + α3 xᵀx' [+ α4⁻¹ δ]``.

    Args:
      xa: ``[N, Qi]`` dynamics inputs (``Qi = Q`` first order, ``2Q`` second order).
      xb: ``[M, Qi]``.
      log_kx: ``[4]`` log of (α1, α2, α3, α4).
      white: add ``α4⁻¹ I``.

    Returns:
      ``[N, M]`` kernel matrix.

    References:
      Wang et al. 2008, eq. (11) (linear + RBF). For second order the paper uses separate
      widths for ``x_{t-1}`` and ``x_{t-2}``; we use one width on the stacked input.
    """
    la = jnp.exp(clamp_log(log_kx, LOG_BOUNDS_X))
    k = la[0] * jnp.exp(-0.5 * la[1] * sqdist(xa, xb)) + la[2] * (xa @ xb.T)
    if white:
        k = k + jnp.eye(xa.shape[0], dtype=k.dtype) / la[3]
    return k


def _nll_parts(k: jax.Array, r: jax.Array):
    n, d = r.shape
    chol = jnp.linalg.cholesky(k)
    eye = jnp.eye(n, dtype=k.dtype)
    linv = jax.scipy.linalg.solve_triangular(chol, eye, lower=True)
    # K⁻¹ = L⁻ᵀ L⁻¹ as a second triangular solve: cheaper than the dense product on CPU.
    kinv = jax.scipy.linalg.solve_triangular(chol, linv, lower=True, trans=1)
    alpha = kinv @ r
    logdet = 2.0 * jnp.sum(jnp.log(jnp.diagonal(chol)))
    value = 0.5 * d * logdet + 0.5 * jnp.sum(r * alpha) + 0.5 * n * d * math.log(2 * math.pi)
    return value, kinv, alpha


@jax.custom_vjp
def gp_nll(k: jax.Array, r: jax.Array) -> jax.Array:
    """Gaussian-process negative log-likelihood of ``D`` independent columns.

    ``L = D/2 ln|K| + 1/2 tr(K⁻¹ R Rᵀ) + N D/2 ln 2π``.

    The VJP is hand-written: ``∂L/∂K = ½ (D K⁻¹ − K⁻¹ R Rᵀ K⁻¹)`` and ``∂L/∂R = K⁻¹ R``, from
    one Cholesky and one triangular inverse, instead of differentiating through the
    factorisation. A failed Cholesky gives a non-finite value (callers test ``isfinite``).

    Args:
      k: ``[N, N]`` symmetric positive-definite kernel matrix.
      r: ``[N, D]`` targets (``Y W`` for the observation model, ``X_out`` for dynamics).

    Returns:
      Scalar.

    References:
      Wang et al. 2008, eqs. (7) and (10); Lawrence 2005, eq. (6) and its gradient.
    """
    return _nll_parts(k, r)[0]


def _gp_nll_fwd(k, r):
    value, kinv, alpha = _nll_parts(k, r)
    return value, (kinv, alpha)


def _gp_nll_bwd(res, g):
    kinv, alpha = res
    d = alpha.shape[1]
    dk = 0.5 * (d * kinv - alpha @ alpha.T)
    return g * dk, g * alpha


gp_nll.defvjp(_gp_nll_fwd, _gp_nll_bwd)


def gp_nll_reference_autodiff(k: jax.Array, r: jax.Array) -> jax.Array:
    """Same value as :func:`gp_nll`, differentiated by autodiff through the Cholesky."""
    n, d = r.shape
    chol = jnp.linalg.cholesky(k)
    alpha = jax.scipy.linalg.cho_solve((chol, True), r)
    logdet = 2.0 * jnp.sum(jnp.log(jnp.diagonal(chol)))
    return 0.5 * d * logdet + 0.5 * jnp.sum(r * alpha) + 0.5 * n * d * math.log(2 * math.pi)
