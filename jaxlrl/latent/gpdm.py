"""Gaussian Process Dynamical Model (multi-sequence, first/second order, balanced).

Objective (Wang, Fleet & Hertzmann, TPAMI 2008, eqs. 6–16; balanced weighting after
Urtasun, Fleet & Fua, CVPR 2006)::

    L = L_Y + λ L_X + Σ ln θ_Y + Σ ln α + Σ_d w_d² / (2κ²)
    L_Y = D/2 ln|K_Y| + ½ tr(K_Y⁻¹ Y W² Yᵀ) − N ln|W|
    L_X = Q/2 ln|K_X| + ½ tr(K_X⁻¹ X_out X_outᵀ) + ½ Σ_p ‖x_{s_p}‖²

with ``K_X`` over the dynamics inputs of all sequences, ``(N − oP) × (N − oP)`` for order
``o`` and ``P`` sequences. Gaussian normalising constants are included so values compare
across models.

Which choices follow the paper and which follow the authors' (Jack Wang's) code:

* paper: the objective terms above, κ = 10³, the linear + RBF dynamics kernel, one
  Gaussian prior per sequence start, ``K_X`` of size ``(N−P)×(N−P)`` (first order);
  λ = D/Q for the balanced GPDM (Urtasun et al.), λ = 1 otherwise;
* code: hyperparameters are optimised as logarithms and the ``1/θ`` priors enter as
  ``+Σ log θ`` with no Jacobian term (the paper's priors are on θ itself); X initialised
  by whitened PCA; second-order / velocity dynamics as in the code's ``modelType``
  options. The prior covers (θ1, θ2, θ4) of the Y kernel (bias excluded) and all four α.
* ours: W is optimised jointly with everything else (as log w) by L-BFGS, instead of the
  code's closed-form update every few iterations; second order uses one RBF width on the
  stacked input ``[x_{t}, x_{t+1}]``.

Shape legend: ``N`` frames, ``D`` channels, ``Q`` latent dims, ``P`` sequences.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

from jaxlrl.latent.gplvm import GPParams, obs_parts
from jaxlrl.latent.kernels import (
    DYN_BOUNDS,
    RBF_BOUNDS,
    DynParams,
    add_diagonal,
    clamp_log,
    dyn_kernel,
)
from jaxlrl.latent.likelihood import gp_nll, gp_nll_pair

__all__ = ["KAPPA", "dynamics_indices", "dynamics_pairs", "dyn_nll", "gpdm_objective"]

#: Width of the Gaussian prior on the channel scales w_d (Wang et al. 2008, §3.3).
KAPPA = 1e3


def dynamics_indices(seq_starts, n: int, order: int) -> tuple[np.ndarray, np.ndarray]:
    """Window starts and prior frames of a multi-sequence dataset.

    Args:
      seq_starts: ``[P]`` first-frame index of each sequence (ascending, first is 0).
      n: number of frames ``N``.
      order: dynamics order ``o`` (1 or 2).

    Returns:
      ``(in_idx [N − oP], start_idx [oP])``: ``in_idx`` are the frames ``t`` such that
      ``t + o`` is in the same sequence (window ``t .. t+o``); ``start_idx`` the first ``o``
      frames of each sequence (they get the start prior).
    """
    starts = np.asarray(seq_starts, dtype=np.int64)
    ends = np.append(starts[1:], n)
    in_idx, start_idx = [], []
    for s, e in zip(starts, ends):
        in_idx.extend(range(s, e - order))
        start_idx.extend(range(s, s + order))
    return np.asarray(in_idx, dtype=np.int32), np.asarray(start_idx, dtype=np.int32)


def dynamics_pairs(
    x: jax.Array, in_idx: jax.Array, *, order: int, velocity: bool
) -> tuple[jax.Array, jax.Array]:
    """Dynamics inputs and outputs from latents.

    Args:
      x: ``[N, Q]`` latents.
      in_idx: ``[M]`` window starts from :func:`dynamics_indices`.
      order: 1 (``x_t → x_{t+1}``) or 2 (``[x_t, x_{t+1}] → x_{t+2}``).
      velocity: outputs are ``x_{t+o} − x_{t+o−1}`` instead of ``x_{t+o}``.

    Returns:
      ``(x_in [M, oQ], x_out [M, Q])``.
    """
    if order == 1:
        x_in = x[in_idx]
    else:
        x_in = jnp.concatenate([x[in_idx], x[in_idx + 1]], axis=1)
    x_out = x[in_idx + order]
    if velocity:
        x_out = x_out - x[in_idx + order - 1]
    return x_in, x_out


def dyn_nll(
    x: jax.Array,
    kx: DynParams,
    in_idx: jax.Array,
    start_idx: jax.Array,
    *,
    order: int,
    velocity: bool,
    jitter: jax.Array | float,
    impl: str = "auto",
) -> jax.Array:
    """Dynamics term ``L_X`` (with start priors and normalising constants).

    References:
      Wang et al. 2008, eqs. (10)–(12) (first order), §3.2 (higher order).
    """
    k, x_out, prior = dyn_parts(
        x, kx, in_idx, start_idx, order=order, velocity=velocity, jitter=jitter
    )
    return gp_nll(k, x_out, impl=impl) + prior


def dyn_parts(x, kx, in_idx, start_idx, *, order, velocity, jitter):
    """``(K_X, X_out, start prior)``: :func:`dyn_nll` is ``gp_nll(K_X, X_out) + prior``."""
    x_in, x_out = dynamics_pairs(x, in_idx, order=order, velocity=velocity)
    k = add_diagonal(dyn_kernel(x_in, x_in, kx, white=True), jitter)
    xs = x[start_idx]
    prior = 0.5 * jnp.sum(xs * xs) + 0.5 * xs.size * math.log(2 * math.pi)
    return k, x_out, prior


def gpdm_objective(
    params: GPParams,
    y: jax.Array,
    in_idx: jax.Array,
    start_idx: jax.Array,
    *,
    lam: float,
    order: int = 1,
    velocity: bool = False,
    bias: bool = False,
    jitter: jax.Array | float = 1e-8,
    impl: str = "auto",
    side_by_side: bool = True,
) -> jax.Array:
    """GPDM negative log-posterior (see the module docstring for the formula).

    Args:
      params: ``x [N, Q]``, ``ky``, ``kx`` (named log-hyperparameters), ``log_w [D]``.
      y: ``[N, D]`` standardised data.
      in_idx: ``[N − oP]`` window starts (:func:`dynamics_indices`).
      start_idx: ``[oP]`` first frames of each sequence.
      lam: weight λ of ``L_X`` (1, or D/Q for the balanced GPDM).
      order: dynamics order (1 or 2).
      velocity: model velocities ``x_{t+o} − x_{t+o−1}``.
      bias: add a bias term to the Y kernel (not in the paper; no prior on it).
      jitter: diagonal jitter for both kernel matrices.
      impl: likelihood route (static; :func:`jaxlrl.latent.likelihood.gp_nll_pair`).
      side_by_side: the native route runs both likelihoods on two threads (static).

    Returns:
      Scalar objective (lower is better).

    References:
      Wang et al. 2008, eqs. (6)–(16); Urtasun et al. 2006 (balanced λ = D/Q).
    """
    k_y, r_y, extra_y = obs_parts(params.x, params.ky, params.log_w, y, bias=bias, jitter=jitter)
    k_x, r_x, prior_x = dyn_parts(
        params.x, params.kx, in_idx, start_idx, order=order, velocity=velocity, jitter=jitter
    )
    nll_y, nll_x = gp_nll_pair(k_y, r_y, k_x, r_x, impl=impl, side_by_side=side_by_side)
    l_y, l_x = nll_y + extra_y, nll_x + prior_x
    ly = clamp_log(params.ky, RBF_BOUNDS)
    lx = clamp_log(params.kx, DYN_BOUNDS)
    # +Σ log θ over (θ1, θ2, θ4) and all four α; the α sum as one 4-vector reduction
    hyper = ly.log_var + ly.log_gamma + ly.log_beta + jnp.sum(jnp.stack(lx))
    w2 = jnp.exp(2.0 * params.log_w)
    return l_y + lam * l_x + hyper + jnp.sum(w2) / (2.0 * KAPPA**2)
