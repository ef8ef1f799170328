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
* ours: W is optimised jointly with everything else (as log w) by L-BFGS (``w_update =
  "joint"``, the default), or (``"profile"``) set at every evaluation to its closed-form
  optimum given X and the kernel, ``w_d² = N / (y_dᵀ K_Y⁻¹ y_d + κ⁻²)`` — the code's
  closed-form update, made at every evaluation instead of every few iterations, so the
  objective minimised is the profile over W and its gradient (envelope theorem) is the
  partial one at that W; second order uses one RBF width on the stacked input
  ``[x_{t}, x_{t+1}]``;
* ours: the noise floor holds per channel. Channel d's noise variance in standardised
  units is ``1 / (β w_d²)``; each ``w_d`` is capped so that ``β w_d² ≤``
  :data:`CHANNEL_PRECISION_MAX` (the floor ``β`` has on its own, ``RBF_BOUNDS``). Without
  the cap W sidesteps β's floor: on noise-free data (the embedded generator) the channels
  the GP interpolates exactly drive ``w_d`` up towards κ, and the objective falls without
  bound while X barely moves (``docs/convergence.md``).

Shape legend: ``N`` frames, ``D`` channels, ``Q`` latent dims, ``P`` sequences.
"""

from __future__ import annotations

import functools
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
from jaxlrl.latent.likelihood import gp_nll, gp_nll_pair, gp_nll_pair_parts

__all__ = [
    "CHANNEL_PRECISION_MAX",
    "KAPPA",
    "W_UPDATES",
    "channel_log_w",
    "closed_form_log_w",
    "dynamics_indices",
    "dynamics_pairs",
    "dyn_nll",
    "gpdm_objective",
]

#: Width of the Gaussian prior on the channel scales w_d (Wang et al. 2008, §3.3).
KAPPA = 1e3
#: Largest noise precision ``β w_d²`` of a channel (standardised units): β's own floor.
CHANNEL_PRECISION_MAX = math.exp(RBF_BOUNDS.log_beta[1])
#: How the channel scales W are fitted (``FitConfig.w_update``): ``"joint"`` with the
#: other parameters, ``"profile"`` in closed form at every evaluation.
W_UPDATES = ("joint", "profile")


def closed_form_log_w(k: jax.Array, y: jax.Array) -> jax.Array:
    """``[D]`` the uncapped closed-form ``ln w_d = ½ ln(N / (y_dᵀK⁻¹y_d + κ⁻²))`` for the
    pose kernel matrix ``k`` (XLA's Cholesky; what models and diagnostics store, not what
    the fit evaluates: :func:`_profile_y` takes ``q`` from the likelihood call itself)."""
    chol = jnp.linalg.cholesky(k)
    q = jnp.sum(y * jax.scipy.linalg.cho_solve((chol, True), y), axis=0)
    return 0.5 * jnp.log(y.shape[0] / (q + 1.0 / KAPPA**2))


def channel_log_w(
    params: GPParams,
    y: jax.Array,
    *,
    bias: bool,
    jitter: jax.Array | float,
    w_update: str = "joint",
) -> jax.Array:
    """``[D]`` the log channel scales the objective uses: ``params.log_w`` (``"joint"``)
    or the closed-form optimum :func:`closed_form_log_w` given ``params.x`` and
    ``params.ky`` (``"profile"``; its gradient stopped: by the envelope theorem the
    profile's gradient is the partial one), each capped at ``½ (ln`` CHANNEL_PRECISION_MAX
    ``− ln β)`` so no channel's noise precision exceeds the floor. The cap depends on β
    and passes its gradient (a channel at the cap is not at a stationary point in w).
    """
    log_beta = clamp_log(params.ky, RBF_BOUNDS).log_beta
    cap = 0.5 * (math.log(CHANNEL_PRECISION_MAX) - log_beta)
    if w_update == "profile":
        k, _, _ = obs_parts(params.x, params.ky, None, y, bias=bias, jitter=jitter)
        log_w = jax.lax.stop_gradient(closed_form_log_w(k, y))
    elif w_update == "joint":
        log_w = params.log_w
    else:
        raise ValueError(f"unknown w_update {w_update!r}; expected one of {W_UPDATES}")
    return jnp.minimum(log_w, cap)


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


def _profile_y(v0, gk0, a0, y, cap):
    """The observation term at the closed-form W from the likelihood of ``R = Y``:
    ``(value, K-gradient, ∂/∂cap)``.

    With ``q_d = y_dᵀK⁻¹y_d`` (``α₀ = K⁻¹Y``), ``ln w_d = min(½ ln(N/(q_d + κ⁻²)), cap)``
    and ``v0`` the likelihood at ``W = I``: value ``= v0 + ½Σ(w_d² − 1)q_d − NΣ ln w_d +
    Σw_d²/(2κ²)``; its K-gradient at that W (envelope theorem) ``½(D K⁻¹ − α₀W²α₀ᵀ) =
    G₀ + ½ α₀(I − W²)α₀ᵀ``, in the routes' upper-triangular form; ``∂/∂ cap = Σ_d (w_d²q_d − N +
    w_d²/κ²)`` over the channels where the (one, scalar) cap binds."""
    n = y.shape[0]
    q = jnp.sum(y * a0, axis=0)
    free = 0.5 * jnp.log(n / (q + 1.0 / KAPPA**2))
    log_w = jnp.minimum(free, cap)
    w2 = jnp.exp(2.0 * log_w)
    value = v0 + 0.5 * jnp.sum((w2 - 1.0) * q) - n * jnp.sum(log_w) + jnp.sum(w2) / (2 * KAPPA**2)
    sm = (a0 * (1.0 - w2)[None, :]) @ a0.T  # 2 · ½ α₀(I − W²)α₀ᵀ
    gk = gk0 + jnp.triu(sm) - 0.5 * jnp.diag(jnp.diagonal(sm))
    dcap = jnp.sum(jnp.where(free > cap, w2 * q - n + w2 / KAPPA**2, 0.0))
    return value, gk, dcap


@functools.cache
def _profiled_pair(impl: str, side_by_side: bool):
    """``(k_y, y, cap, k_x, r_x) -> (L_Y at the closed-form W, gp_nll(k_x, r_x))`` in one
    likelihood-pair call, with its VJP; one custom_vjp object per route and setting. ``L_Y``
    includes ``−N ln|W|`` and W's prior."""

    def fwd(k_y, y, cap, k_x, r_x):
        v0, gk0, a0, v_x, g_x, a_x = gp_nll_pair_parts(
            k_y, y, k_x, r_x, impl=impl, side_by_side=side_by_side
        )
        value, gk, dcap = _profile_y(v0, gk0, a0, y, cap)
        return (value, v_x), (gk, dcap, g_x, a_x, y)

    @jax.custom_vjp
    def pair(k_y, y, cap, k_x, r_x):
        return fwd(k_y, y, cap, k_x, r_x)[0]

    def bwd(res, cot):
        gk, dcap, g_x, a_x, y = res
        return cot[0] * gk, jnp.zeros_like(y), cot[0] * dcap, cot[1] * g_x, cot[1] * a_x

    pair.defvjp(fwd, bwd)
    return pair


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
    w_update: str = "joint",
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
      w_update: ``"joint"`` (``params.log_w``) or ``"profile"`` (closed-form W), both
        capped at the per-channel noise floor (:func:`channel_log_w`; static).

    Returns:
      Scalar objective (lower is better).

    References:
      Wang et al. 2008, eqs. (6)–(16); Urtasun et al. 2006 (balanced λ = D/Q).
    """
    if w_update == "profile":  # W in closed form from the same factorisation (_profile_y)
        k_y, _, _ = obs_parts(params.x, params.ky, None, y, bias=bias, jitter=jitter)
    else:
        log_w = channel_log_w(params, y, bias=bias, jitter=jitter, w_update=w_update)
        k_y, r_y, extra_y = obs_parts(params.x, params.ky, log_w, y, bias=bias, jitter=jitter)
    k_x, r_x, prior_x = dyn_parts(
        params.x, params.kx, in_idx, start_idx, order=order, velocity=velocity, jitter=jitter
    )
    ly = clamp_log(params.ky, RBF_BOUNDS)
    if w_update == "profile":
        cap = 0.5 * (math.log(CHANNEL_PRECISION_MAX) - ly.log_beta)
        l_y, nll_x = _profiled_pair(impl, bool(side_by_side))(k_y, y, cap, k_x, r_x)
        l_x, w_terms = nll_x + prior_x, 0.0  # l_y holds −N ln|W| and W's prior
    else:
        nll_y, nll_x = gp_nll_pair(k_y, r_y, k_x, r_x, impl=impl, side_by_side=side_by_side)
        l_y, l_x = nll_y + extra_y, nll_x + prior_x
        w_terms = jnp.sum(jnp.exp(2.0 * log_w)) / (2.0 * KAPPA**2)
    lx = clamp_log(params.kx, DYN_BOUNDS)
    # +Σ log θ over (θ1, θ2, θ4) and all four α; the α sum as one 4-vector reduction
    hyper = ly.log_var + ly.log_gamma + ly.log_beta + jnp.sum(jnp.stack(lx))
    return l_y + lam * l_x + hyper + w_terms
