"""Sparse (inducing-point) GPLVM and GPDM: Titsias' collapsed variational bound.

Each GP mapping (latents → poses, and for the GPDM ``x_t → x_{t+1}``) gets ``M`` inducing
inputs ``Z [M, Q]`` that are optimised with the latents. The exact term
``gp_nll(K_nn + σ²I, R)`` is replaced by the negative collapsed bound (Titsias 2009, eq. 9)::

    F = D/2 ln|Q_nn + σ²I| + ½ tr((Q_nn + σ²I)⁻¹ R Rᵀ) + ND/2 ln 2π + D/(2σ²) tr(K_nn − Q_nn)
    Q_nn = K_nm K_mm⁻¹ K_mn

an upper bound on the exact term that equals it when ``Z`` are the training inputs (then
``Q_nn = K_nn`` up to the jitter of ``K_mm``). With ``L = chol(K_mm)``, ``A = L⁻¹K_mn / σ``
``[M, N]``, ``B = I + AAᵀ = L_B L_Bᵀ`` and ``c = L_B⁻¹ A R / σ`` ``[M, D]``::

    ln|Q_nn + σ²I| = N ln σ² + 2 Σ ln diag L_B
    tr((Q_nn + σ²I)⁻¹ R Rᵀ) = ‖R‖² / σ² − ‖c‖²
    tr Q_nn = σ² ‖A‖²

so one objective costs ``O(N M²)`` time and ``O(N M)`` memory instead of ``O(N³)`` and
``O(N²)``. The predictive of the bound's optimal ``q(u)`` (Titsias 2009, eq. 6) at ``x*``
with ``k* = k(Z, x*)`` is ``μ = k*ᵀ α``, ``α = L⁻ᵀ L_B⁻ᵀ c`` ``[M, D]`` and
``σ²(x*) = k(x*, x*) − ‖L⁻¹k*‖² + ‖L_B⁻¹ L⁻¹ k*‖²`` (:func:`sparse_cache`; the exact
model is the special case without the last term, see :mod:`jaxlrl.latent.predict`).

The GPDM keeps every other term of :func:`jaxlrl.latent.gpdm.gpdm_objective` (W, start
priors, the ``+Σ ln θ`` hyperparameter priors, λ); only the two GP likelihoods change.
The gradients are XLA's autodiff (an ``M × M`` Cholesky and ``M × N`` triangular solves:
cheap next to the exact model's hand-written ``N × N`` VJP).

Shape legend: ``N`` frames, ``M`` inducing points, ``D`` channels, ``Q`` latent dims,
``Qi`` dynamics input dims.

References:
  Titsias, "Variational learning of inducing variables in sparse Gaussian processes",
  AISTATS 2009 (eqs. 6, 9). Titsias & Lawrence, "Bayesian Gaussian process latent variable
  model", AISTATS 2010 (the same bound for a GPLVM's mapping). Wang, Fleet & Hertzmann,
  TPAMI 2008 (the GPDM terms kept).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxlrl.latent.gpdm import CHANNEL_PRECISION_MAX, KAPPA, channel_log_w, dynamics_pairs
from jaxlrl.latent.gplvm import x_prior_nll
from jaxlrl.latent.kernels import (
    DYN_BOUNDS,
    RBF_BOUNDS,
    DynParams,
    RBFParams,
    add_diagonal,
    clamp_log,
    dyn_kernel,
    rbf_y,
)

__all__ = [
    "SparseParams",
    "KMM_JITTER",
    "vfe_nll",
    "vfe_cache",
    "obs_terms",
    "dyn_terms",
    "sparse_gplvm_objective",
    "sparse_gpdm_objective",
    "vfe_nll_profiled",
    "sparse_channel_log_w",
    "sparse_cache",
    "inducing_indices",
]

#: Jitter added to ``K_mm``, relative to the kernel variance, besides the fit's jitter
#: (inducing points that drift together make ``K_mm`` singular; GPy uses the same order).
KMM_JITTER = 1e-6


class SparseParams(NamedTuple):
    """Unconstrained parameters of a sparse model (what the optimiser sees): those of
    :class:`~jaxlrl.latent.gplvm.GPParams` plus the inducing inputs. Leaves a model does
    not use (``kx``, ``log_w``, ``z_x`` in a GPLVM) get zero gradient."""

    x: jax.Array  # [N, Q] latents
    ky: RBFParams  # [] each: observation-kernel log-hyperparameters
    kx: DynParams  # [] each: dynamics-kernel log-hyperparameters (GPDM)
    log_w: jax.Array  # [D] log per-channel scales w_d (GPDM)
    z_y: jax.Array  # [M, Q] inducing inputs of the pose mapping
    z_x: jax.Array  # [M, Qi] inducing inputs of the dynamics mapping (GPDM)


def inducing_indices(n: int, m: int) -> np.ndarray:
    """``m`` frame indices spread evenly over ``0 .. n−1`` (``[m]`` int64, all distinct for
    ``m ≤ n``): where the inducing inputs start (on the PCA latents)."""
    m = min(int(m), int(n))
    return np.unique(np.round(np.linspace(0, n - 1, m)).astype(np.int64))


def _vfe_parts(kmm, kmn, r, noise_var):
    """``(L, L_B, AAᵀ, c)`` of the bound (module docstring). ``A`` by a triangular solve
    (``M²N``), not from ``Φ = K_mn K_nm`` (cheaper, but ``L⁻¹ΦL⁻ᵀ`` squares the condition
    number of ``K_mm``: at N = 10⁴ its noisy objective stalled L-BFGS's line search)."""
    sigma = jnp.sqrt(noise_var)
    chol = jnp.linalg.cholesky(kmm)
    a = jax.scipy.linalg.solve_triangular(chol, kmn, lower=True) / sigma  # [M, N]
    aat = a @ a.T
    chol_b = jnp.linalg.cholesky(add_diagonal(aat, 1.0))
    c = jax.scipy.linalg.solve_triangular(chol_b, a @ r, lower=True) / sigma  # [M, D]
    return chol, chol_b, aat, c


@jax.custom_vjp
def vfe_nll(
    kmm: jax.Array, kmn: jax.Array, kdiag_sum: jax.Array, r: jax.Array, noise_var: jax.Array
) -> jax.Array:
    """Negative collapsed bound ``F`` (module docstring) of outputs ``r [N, D]``, with a
    hand-written VJP (see :func:`_vfe_bwd`).

    Args:
      kmm: ``[M, M]`` kernel of the inducing inputs (with its jitter, no noise).
      kmn: ``[M, N]`` cross kernel.
      kdiag_sum: ``[]`` ``tr K_nn`` (noise-free).
      r: ``[N, D]`` outputs.
      noise_var: ``[]`` noise variance ``σ²``.

    Returns:
      Scalar ``F ≥ gp_nll(K_nn + σ²I, r)`` (equal when ``Z`` are the inputs).

    References:
      Titsias 2009, eq. (9).
    """
    return _vfe_fwd(kmm, kmn, kdiag_sum, r, noise_var)[0]


def _vfe_fwd(kmm, kmn, kdiag_sum, r, noise_var):
    n, d = r.shape
    chol, chol_b, aat, c = _vfe_parts(kmm, kmn, r, noise_var)
    tr_aat = jnp.trace(aat)
    logdet = n * jnp.log(noise_var) + 2.0 * jnp.sum(jnp.log(jnp.diagonal(chol_b)))
    rr = jnp.sum(r * r)
    cc = jnp.sum(c * c)
    quad = rr / noise_var - cc
    trace = kdiag_sum / noise_var - tr_aat
    value = 0.5 * d * logdet + 0.5 * quad + 0.5 * n * d * math.log(2 * math.pi) + 0.5 * d * trace
    res = (kmn, r, noise_var, kdiag_sum, chol, chol_b, aat, c, rr, cc)
    return value, res


def _vfe_bwd(res, g):
    """VJP of :func:`vfe_nll`. With ``Σ = (K_mm + Φ/σ²)⁻¹ = L⁻ᵀB⁻¹L⁻¹``, ``V = L_B⁻ᵀc`` and
    ``α = L⁻ᵀV`` (the predictive weights):
    ``∂F/∂K_mm = D/2 L⁻ᵀ(B⁻¹ − I + AAᵀ)L⁻¹ + ααᵀ/2``,
    ``∂F/∂K_mn = (W K_mn − α Rᵀ)/σ²`` with ``W = D L⁻ᵀ(B⁻¹ − I)L⁻¹ + ααᵀ``,
    ``∂F/∂R = (R − K_nm α)/σ²``, ``∂F/∂tr K_nn = D/(2σ²)`` and
    ``∂F/∂σ² = [DN − D tr(B⁻¹AAᵀ) + D‖A‖² + 2‖c‖² − tr(VᵀAAᵀV)]/(2σ²)
    − (‖R‖² + D tr K_nn)/(2σ⁴)``: one ``M²N`` and two ``MND`` products, where autodiff of
    the forward pass (two triangular solves and their transposes) does about six ``M²N``."""
    kmn, r, s, kdiag_sum, chol, chol_b, aat, c, rr, cc = res
    n, d = r.shape
    m = chol.shape[0]
    tri = jax.scipy.linalg.solve_triangular
    eye = jnp.eye(m, dtype=chol.dtype)
    b_inv = jax.scipy.linalg.cho_solve((chol_b, True), eye)
    v = tri(chol_b.T, c, lower=False)  # [M, D]
    alpha = tri(chol.T, v, lower=False)  # [M, D]

    def whiten(x):  # L⁻ᵀ X L⁻¹ for symmetric X
        t = tri(chol.T, x, lower=False)
        return tri(chol.T, t.T, lower=False).T

    aa = alpha @ alpha.T
    inner = whiten(b_inv - eye)
    d_kmm = 0.5 * d * (inner + whiten(aat)) + 0.5 * aa
    w = d * inner + aa
    d_kmn = (w @ kmn - alpha @ r.T) / s
    d_r = (r - kmn.T @ alpha) / s
    d_kdiag = 0.5 * d / s
    d_s = (
        d * n - d * jnp.sum(b_inv * aat) + d * jnp.trace(aat) + 2.0 * cc - jnp.sum(v * (aat @ v))
    ) / (2.0 * s) - (rr + d * kdiag_sum) / (2.0 * s * s)
    d_kmm = 0.5 * (d_kmm + d_kmm.T)
    return (
        g * d_kmm,
        g * d_kmn,
        (g * d_kdiag).astype(kdiag_sum.dtype),
        g * d_r,
        (g * d_s).astype(s.dtype),
    )


vfe_nll.defvjp(_vfe_fwd, _vfe_bwd)


@jax.custom_vjp
def vfe_nll_profiled(kmm, kmn, kdiag_sum, y, noise_var, cap):
    """The pose term of the sparse GPDM at the closed-form channel scales:
    ``F(R = Y W*) − N ln|W*| + Σ w_d²/(2κ²)`` with ``ln w*_d = min(½ ln(N / (q_d + κ⁻²)),
    cap)`` and ``q_d = y_dᵀ(Q + σ²I)⁻¹y_d`` from the bound's own factors at ``R = Y``
    (``c`` is linear in R, so ``c(Y W) = c(Y) W``: no second factorisation). Its VJP is the
    bound's at that W (envelope theorem) plus the scalar ``cap``'s term for the channels
    the cap holds (:func:`jaxlrl.latent.gpdm.channel_log_w` is the exact GP's).
    """
    return _vfe_profiled_fwd(kmm, kmn, kdiag_sum, y, noise_var, cap)[0]


def _vfe_profiled_fwd(kmm, kmn, kdiag_sum, y, noise_var, cap):
    n, d = y.shape
    chol, chol_b, aat, c0 = _vfe_parts(kmm, kmn, y, noise_var)
    yy = jnp.sum(y * y, axis=0)
    cc0 = jnp.sum(c0 * c0, axis=0)
    q = yy / noise_var - cc0
    free = 0.5 * jnp.log(n / (q + 1.0 / KAPPA**2))
    log_w = jnp.minimum(free, cap)
    w = jnp.exp(log_w)
    w2 = w * w
    r, c = y * w[None, :], c0 * w[None, :]
    rr, cc = jnp.sum(w2 * yy), jnp.sum(w2 * cc0)
    logdet = n * jnp.log(noise_var) + 2.0 * jnp.sum(jnp.log(jnp.diagonal(chol_b)))
    trace = kdiag_sum / noise_var - jnp.trace(aat)
    value = (
        0.5 * d * logdet
        + 0.5 * (rr / noise_var - cc)
        + 0.5 * n * d * math.log(2 * math.pi)
        + 0.5 * d * trace
        - n * jnp.sum(log_w)
        + jnp.sum(w2) / (2.0 * KAPPA**2)
    )
    d_cap = jnp.sum(jnp.where(free > cap, w2 * q - n + w2 / KAPPA**2, 0.0))
    res = (kmn, r, noise_var, kdiag_sum, chol, chol_b, aat, c, rr, cc)
    return value, (res, d_cap, y)


def _vfe_profiled_bwd(res, g):
    bound, d_cap, y = res
    d_kmm, d_kmn, d_kdiag, _, d_s = _vfe_bwd(bound, g)
    return d_kmm, d_kmn, d_kdiag, jnp.zeros_like(y), d_s, (g * d_cap).astype(d_s.dtype)


vfe_nll_profiled.defvjp(_vfe_profiled_fwd, _vfe_profiled_bwd)


def sparse_channel_log_w(params: SparseParams, y, *, bias: bool, jitter) -> jax.Array:
    """``[D]`` the closed-form log channel scales :func:`vfe_nll_profiled` uses, for the
    stored model of a sparse ``w_update = "profile"`` fit."""
    kmm, kmn, _, s2 = obs_terms(params.x, params.z_y, params.ky, bias=bias, jitter=jitter)
    _, _, _, c0 = _vfe_parts(kmm, kmn, y, s2)
    q = jnp.sum(y * y, axis=0) / s2 - jnp.sum(c0 * c0, axis=0)
    cap = 0.5 * (math.log(CHANNEL_PRECISION_MAX) - clamp_log(params.ky, RBF_BOUNDS).log_beta)
    return jnp.minimum(0.5 * jnp.log(y.shape[0] / (q + 1.0 / KAPPA**2)), cap)


def vfe_cache(kmm, kmn, r, noise_var) -> tuple[jax.Array, jax.Array, jax.Array]:
    """``(L [M, M], L_B [M, M], α [M, D])`` for predictions (module docstring)."""
    chol, chol_b, _, c = _vfe_parts(kmm, kmn, r, noise_var)
    t = jax.scipy.linalg.solve_triangular(chol_b.T, c, lower=False)
    alpha = jax.scipy.linalg.solve_triangular(chol.T, t, lower=False)
    return chol, chol_b, alpha


def _kmm_jitter(log_var, jitter):
    return jitter + KMM_JITTER * jnp.exp(log_var)


def obs_terms(x, z, ky: RBFParams, *, bias: bool, jitter):
    """``(K_mm, K_mn, tr K_nn, σ²)`` of the pose mapping with inducing inputs ``z [M, Q]``."""
    p = clamp_log(ky, RBF_BOUNDS)
    kmm = add_diagonal(rbf_y(z, z, ky, bias=bias, white=False), _kmm_jitter(p.log_var, jitter))
    kmn = rbf_y(z, x, ky, bias=bias, white=False)
    prior = jnp.exp(p.log_var) + (jnp.exp(p.log_bias) if bias else 0.0)
    return kmm, kmn, x.shape[0] * prior, jnp.exp(-p.log_beta) + jitter


def dyn_terms(x_in, z, kx: DynParams, *, jitter):
    """``(K_mm, K_mn, tr K_nn, σ²)`` of the dynamics mapping with inducing inputs ``z``."""
    p = clamp_log(kx, DYN_BOUNDS)
    kmm = add_diagonal(dyn_kernel(z, z, kx, white=False), _kmm_jitter(p.log_var, jitter))
    kmn = dyn_kernel(z, x_in, kx, white=False)
    kdiag = x_in.shape[0] * jnp.exp(p.log_var) + jnp.exp(p.log_lin) * jnp.sum(x_in * x_in)
    return kmm, kmn, kdiag, jnp.exp(-p.log_beta) + jitter


def sparse_gplvm_objective(
    params: SparseParams, y: jax.Array, *, bias: bool, x_prior: bool, jitter
) -> jax.Array:
    """Sparse GPLVM: the bound of the pose mapping ``[+ ½‖X‖²]`` (W = I), the sparse
    counterpart of :func:`jaxlrl.latent.gplvm.gplvm_objective`."""
    kmm, kmn, tr, s2 = obs_terms(params.x, params.z_y, params.ky, bias=bias, jitter=jitter)
    value = vfe_nll(kmm, kmn, tr, y, s2)
    if x_prior:
        value = value + x_prior_nll(params.x)
    return value


def sparse_gpdm_objective(
    params: SparseParams,
    y: jax.Array,
    in_idx: jax.Array,
    start_idx: jax.Array,
    *,
    lam: float,
    order: int = 1,
    velocity: bool = False,
    bias: bool = False,
    jitter=1e-8,
    w_update: str = "joint",
) -> jax.Array:
    """Sparse GPDM: :func:`jaxlrl.latent.gpdm.gpdm_objective` with both GP likelihoods
    replaced by their collapsed bounds (pose mapping on ``z_y``, dynamics on ``z_x``);
    ``w_update = "profile"`` (static) takes the channel scales in closed form
    (:func:`vfe_nll_profiled`).

    References:
      Wang et al. 2008, eqs. (6)–(16); Titsias 2009, eq. (9).
    """
    x = params.x
    if w_update == "profile":  # W in closed form from the bound's factors; l_y has W's terms
        kmm, kmn, tr, s2 = obs_terms(x, params.z_y, params.ky, bias=bias, jitter=jitter)
        cap = 0.5 * (math.log(CHANNEL_PRECISION_MAX) - clamp_log(params.ky, RBF_BOUNDS).log_beta)
        l_y, log_w = vfe_nll_profiled(kmm, kmn, tr, y, s2, cap), None
    else:
        log_w = channel_log_w(params, y, bias=bias, jitter=jitter)  # joint W, the noise floor
        r_y = y * jnp.exp(log_w)[None, :]
        kmm, kmn, tr, s2 = obs_terms(x, params.z_y, params.ky, bias=bias, jitter=jitter)
        l_y = vfe_nll(kmm, kmn, tr, r_y, s2) - x.shape[0] * jnp.sum(log_w)
    x_in, x_out = dynamics_pairs(x, in_idx, order=order, velocity=velocity)
    kmm_x, kmn_x, tr_x, s2_x = dyn_terms(x_in, params.z_x, params.kx, jitter=jitter)
    xs = x[start_idx]
    prior = 0.5 * jnp.sum(xs * xs) + 0.5 * xs.size * math.log(2 * math.pi)
    l_x = vfe_nll(kmm_x, kmn_x, tr_x, x_out, s2_x) + prior
    ly = clamp_log(params.ky, RBF_BOUNDS)
    lx = clamp_log(params.kx, DYN_BOUNDS)
    hyper = ly.log_var + ly.log_gamma + ly.log_beta + jnp.sum(jnp.stack(lx))
    if log_w is None:
        return l_y + lam * l_x + hyper
    w2 = jnp.exp(2.0 * log_w)
    return l_y + lam * l_x + hyper + jnp.sum(w2) / (2.0 * KAPPA**2)


def sparse_cache(params: SparseParams, y, in_idx, *, dynamics, order, velocity, bias, jitter):
    """Prediction caches of a sparse model: ``(L_y, L_By, α_y, Z_x, L_x, L_Bx, α_x)``
    (the dynamics ones ``[0, …]`` for a model without dynamics, ``dynamics=False``)."""
    x = params.x
    r_y = y
    kmm, kmn, _, s2 = obs_terms(x, params.z_y, params.ky, bias=bias, jitter=jitter)
    chol_y, chol_by, alpha_y = vfe_cache(kmm, kmn, r_y, s2)
    q = x.shape[1]
    if dynamics:
        x_in, x_out = dynamics_pairs(x, in_idx, order=order, velocity=velocity)
        kmm_x, kmn_x, _, s2_x = dyn_terms(x_in, params.z_x, params.kx, jitter=jitter)
        chol_x, chol_bx, alpha_x = vfe_cache(kmm_x, kmn_x, x_out, s2_x)
        z_x = params.z_x
    else:
        z_x = jnp.zeros((0, q * order), x.dtype)
        chol_x = jnp.zeros((0, 0), x.dtype)
        chol_bx = jnp.zeros((0, 0), x.dtype)
        alpha_x = jnp.zeros((0, q), x.dtype)
    return chol_y, chol_by, alpha_y, z_x, chol_x, chol_bx, alpha_x
