"""GPLVM: parameters, PCA initialisation and the MAP objective.

Shape legend: ``N`` frames, ``D`` observed channels, ``Q`` latent dims.

References:
  Lawrence, "Probabilistic non-linear principal component analysis with Gaussian process
  latent variable models", JMLR 6, 2005 (eq. 6, objective; §3 PCA initialisation).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxlrl.latent.kernels import RBF_BOUNDS, DynParams, RBFParams, add_diagonal, clamp_log, rbf_y
from jaxlrl.latent.likelihood import fused_rbf_route, gp_nll, gp_nll_rbf

__all__ = ["GPParams", "pca", "obs_nll", "x_prior_nll", "gplvm_objective"]


class GPParams(NamedTuple):
    """Unconstrained parameters shared by every latent model (what the optimiser sees).

    Leaves unused by a model (e.g. ``kx`` in a GPLVM) get zero gradient.
    """

    x: jax.Array  # [N, Q] latents, or back-constraint weights A [N, Q] (bc-gplvm)
    ky: RBFParams  # [] each: observation-kernel log-hyperparameters
    kx: DynParams  # [] each: dynamics-kernel log-hyperparameters (GPDM)
    log_w: jax.Array  # [D] log per-channel scales w_d (GPDM)


def pca(y: np.ndarray, q: int, *, whiten: bool = True) -> np.ndarray:
    """PCA latents of centred data.

    Args:
      y: ``[N, D]`` data (centred inside).
      q: latent dimension ``Q``.
      whiten: scale every latent dimension to unit variance (Wang's GPDM code, GPy);
        otherwise the projections ``Y V_Q`` themselves.

    Returns:
      ``[N, Q]`` float64 latents, sign-fixed so each column's largest entry is positive.
    """
    y = np.asarray(y, dtype=np.float64)
    yc = y - y.mean(axis=0)
    u, s, vt = np.linalg.svd(yc, full_matrices=False)
    x = u[:, :q] * s[:q]
    signs = np.sign(x[np.argmax(np.abs(x), axis=0), np.arange(q)])
    signs[signs == 0] = 1.0
    x = x * signs
    if whiten:
        x = x / np.maximum(x.std(axis=0), 1e-12)
    return x


def obs_nll(
    x: jax.Array,
    ky: RBFParams,
    log_w: jax.Array | None,
    y: jax.Array,
    *,
    bias: bool,
    jitter: jax.Array | float,
    impl: str = "auto",
) -> jax.Array:
    """Observation term ``L_Y = D/2 ln|K_Y| + ½ tr(K_Y⁻¹ Y W² Yᵀ) − N ln|W| + ND/2 ln 2π``.

    Args:
      x: ``[N, Q]`` latents.
      ky: Y-kernel log-hyperparameters.
      log_w: ``[D]`` log channel scales, or ``None`` for ``W = I`` (plain GPLVM).
      y: ``[N, D]`` standardised data.
      bias: include the kernel bias term.
      jitter: added to the diagonal of ``K_Y``.
      impl: likelihood route (:func:`jaxlrl.latent.likelihood.gp_nll`).

    Returns:
      Scalar.

    References:
      Wang et al. 2008, eq. (7) (with W); Lawrence 2005, eq. (6) (W = I).
    """
    if log_w is None and fused_rbf_route(impl, jnp.result_type(x, y), x.shape[1]):
        # the kernel and the likelihood in one (gp_nll_rbf): the same K, fewer N^2 passes
        p = clamp_log(ky, RBF_BOUNDS)
        b = jnp.exp(p.log_bias) if bias else jnp.zeros((), x.dtype)
        jit = jnp.asarray(jitter, x.dtype)
        return gp_nll_rbf(x, p.log_var, p.log_gamma, b, jnp.exp(-p.log_beta), jit, y)
    k, r, extra = obs_parts(x, ky, log_w, y, bias=bias, jitter=jitter)
    return gp_nll(k, r, impl=impl) + extra


def obs_parts(x, ky, log_w, y, *, bias, jitter):
    """``(K_Y, R, extra)``: :func:`obs_nll` is ``gp_nll(K_Y, R) + extra`` with ``R = Y W``
    and ``extra = −N ln|W|`` (``R = Y``, ``extra = 0`` for ``log_w = None``)."""
    k = add_diagonal(rbf_y(x, x, ky, bias=bias, white=True), jitter)
    if log_w is None:
        return k, y, jnp.zeros((), k.dtype)
    return k, y * jnp.exp(log_w)[None, :], -x.shape[0] * jnp.sum(log_w)


def x_prior_nll(x: jax.Array) -> jax.Array:
    """Isotropic unit Gaussian prior ``½‖X‖²_F + NQ/2 ln 2π`` on latents ``[N, Q]``."""
    return 0.5 * jnp.sum(x * x) + 0.5 * x.size * math.log(2 * math.pi)


def gplvm_objective(
    params: GPParams,
    y: jax.Array,
    *,
    bias: bool = True,
    x_prior: bool = True,
    jitter: jax.Array | float = 1e-8,
    impl: str = "auto",
) -> jax.Array:
    """GPLVM negative log-posterior ``L_Y(X) [+ ½‖X‖²]`` with ``W = I``.

    Args:
      params: parameters (``x`` are the latents ``[N, Q]``; ``kx``/``log_w`` unused).
      y: ``[N, D]`` standardised data.
      bias: RBF + bias + white kernel (``False``: RBF + white, as GPy's ``GPLVM(Y, Q, RBF)``).
      x_prior: add the MAP unit-Gaussian prior on ``X`` (``False``: maximum likelihood,
        the objective GPy's GPLVM minimises).
      jitter: diagonal jitter.
      impl: likelihood route (static).

    Returns:
      Scalar objective (lower is better), including Gaussian normalising constants.

    References:
      Lawrence 2005, eq. (6).
    """
    value = obs_nll(params.x, params.ky, None, y, bias=bias, jitter=jitter, impl=impl)
    if x_prior:
        value = value + x_prior_nll(params.x)
    return value
