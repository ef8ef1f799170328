"""Predictions from a fitted model: poses and variances at latent points, dynamics,
rollouts, out-of-sample projection, and the latent grid the RL side consumes.

All predictions use the Cholesky factors cached in the model.

Shape legend: ``M`` query points, ``N`` frames, ``D`` channels, ``Q`` latent dims,
``T`` time steps, ``S`` grid states, ``J`` joints.

References:
  Wang, Fleet & Hertzmann 2008, eqs. (36)–(37) (dynamics mean/variance); Rasmussen &
  Williams 2006, eqs. (2.25)–(2.26) (GP predictive mean and variance).
"""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp
import numpy as np
import optax

from jaxlrl.errors import JaxlrlError
from jaxlrl.latent.kernels import RBF_BOUNDS, clamp_log, dyn_kernel, rbf_y, sqdist
from jaxlrl.latent.model import LatentModel, bc_project, kind_of

__all__ = ["predict", "predict_std", "dynamics_predict", "rollout", "project", "grid_points"]


def _explained(chol, chol_b, kstar_t):
    """``‖L⁻¹k*‖² − ‖L_B⁻¹L⁻¹k*‖²`` per column of ``kstar_t [N, M]``: the variance the data
    explain (exact model: ``chol_b`` is ``None``, ``chol`` of ``K + σ²I``; sparse: ``chol``
    of ``K_mm`` and the bound's ``L_B``, :mod:`jaxlrl.latent.sparse`)."""
    v = jax.scipy.linalg.solve_triangular(chol, kstar_t, lower=True)
    out = jnp.sum(v * v, axis=0)
    if chol_b is not None:  # static: sparse model
        u = jax.scipy.linalg.solve_triangular(chol_b, v, lower=True)
        out = out - jnp.sum(u * u, axis=0)
    return out


def _predict_std(model: LatentModel, x: jax.Array) -> tuple[jax.Array, jax.Array]:
    a = model.arrays
    support = a.z_y if model.spec.sparse else a.x  # training latents or inducing inputs
    kstar = rbf_y(x, support, a.params.ky, bias=model.spec.bias, white=False)  # [M, N]
    mean = kstar @ a.alpha_y
    ky = clamp_log(a.params.ky, RBF_BOUNDS)
    prior = jnp.exp(ky.log_var) + (jnp.exp(ky.log_bias) if model.spec.bias else 0.0)
    # a sparse model's arrays carry L_B (SparseGPLVMArrays / SparseGPDMArrays)
    var = jnp.maximum(prior - _explained(a.chol_y, getattr(a, "chol_by", None), kstar.T), 0.0)
    return mean, var


@jax.jit
def predict_std(model: LatentModel, x: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Predictive mean in standardised units ``[M, D]`` and latent-function variance ``[M]``."""
    return _predict_std(model, x)


@jax.jit
def _predict(model: LatentModel, x):
    mean, var = _predict_std(model, x)
    return model.unstandardise(mean), var


def predict(model: LatentModel, x) -> tuple[jax.Array, jax.Array]:
    """Mean pose and variance at latent points.

    ``μ(x) = Yᵀ K_Y⁻¹ k(x)`` (then un-standardised), ``σ²(x) = k(x, x) − k(x)ᵀ K_Y⁻¹ k(x)``
    (noise-free; in standardised units, the same for every channel up to ``1/w_d²``). A
    sparse model predicts from its inducing inputs (Titsias 2009, eq. 6; see
    :mod:`jaxlrl.latent.sparse`).

    Args:
      model: a fitted model.
      x: ``[M, Q]`` latent points.

    Returns:
      ``(mean [M, D] in data units, var [M])``.
    """
    x = jnp.asarray(x, model.arrays.x.dtype)
    chex.assert_rank(x, 2)
    chex.assert_axis_dimension(x, 1, model.latent_dim)
    return _predict(model, x)


@jax.jit
def _dyn_predict(model: LatentModel, x_in):
    a = model.arrays
    kstar = dyn_kernel(x_in, a.x_in, a.params.kx, white=False)  # [M, Mtr]
    mean = kstar @ a.alpha_x
    kself = jnp.diagonal(dyn_kernel(x_in, x_in, a.params.kx, white=False))
    var = jnp.maximum(kself - _explained(a.chol_x, getattr(a, "chol_bx", None), kstar.T), 0.0)
    return mean, var


def dynamics_predict(model: LatentModel, x_in) -> tuple[jax.Array, jax.Array]:
    """GPDM dynamics mean and variance.

    Args:
      model: a fitted GPDM.
      x_in: ``[M, oQ]`` dynamics inputs (``x_t``, or ``[x_{t-1}, x_t]`` for second order).

    Returns:
      ``(mean [M, Q], var [M])``; the mean is the next latent (or the velocity when the
      model was fitted with ``velocity=True``).

    References:
      Wang et al. 2008, eqs. (36)–(37).
    """
    if not kind_of(model.spec).dynamics:
        raise JaxlrlError(
            f"dynamics prediction needs a GPDM, this model is {model.spec.model!r}", field="model"
        )
    x_in = jnp.asarray(x_in, model.arrays.x.dtype)
    chex.assert_rank(x_in, 2)
    chex.assert_axis_dimension(x_in, 1, model.latent_dim * model.spec.order)
    return _dyn_predict(model, x_in)


def rollout(model: LatentModel, x_init, steps: int) -> jax.Array:
    """Mean-prediction rollout of the GPDM dynamics.

    Args:
      model: a fitted GPDM.
      x_init: ``[o, Q]`` the first ``o`` latents (``o`` = dynamics order).
      steps: number ``T`` of predicted steps.

    Returns:
      ``[o + T, Q]`` the initial latents followed by the predicted ones.
    """
    if not kind_of(model.spec).dynamics:
        raise JaxlrlError(
            f"rollout needs a GPDM, this model is {model.spec.model!r}", field="model"
        )
    x_init = jnp.asarray(x_init, model.arrays.x.dtype)
    order = model.spec.order
    chex.assert_shape(x_init, (order, model.latent_dim))
    return _rollout(model, x_init, int(steps))


def _rollout_impl(model, x_init, steps):
    def step(hist, _):
        x_in = hist.reshape(1, -1)
        mean, _ = _dyn_predict(model, x_in)
        nxt = mean[0] + (hist[-1] if model.spec.velocity else 0.0)
        return jnp.concatenate([hist[1:], nxt[None]], axis=0), nxt

    _, xs = jax.lax.scan(step, x_init, None, length=steps)
    return jnp.concatenate([x_init, xs], axis=0)


_rollout = jax.jit(_rollout_impl, static_argnums=2)


# ---------------------------------------------------------------------------------------
# out-of-sample projection


def _opt_project(model: LatentModel, ystd, x0, iters: int):
    a = model.arrays
    w2 = jnp.exp(2.0 * a.params.log_w) if kind_of(model.spec).dynamics else 1.0
    noise = 1.0 / jnp.exp(clamp_log(a.params.ky, RBF_BOUNDS).log_beta)
    d = ystd.shape[-1]

    def energy(x, yv):
        mean, var = _predict_std(model, x[None])
        s2 = var[0] + noise
        r = yv - mean[0]
        return 0.5 * jnp.sum(w2 * r * r) / s2 + 0.5 * d * jnp.log(s2) + 0.5 * jnp.sum(x * x)

    opt = optax.lbfgs()

    def one(yv, xi):
        fn = lambda x: energy(x, yv)  # noqa: E731
        vg = optax.value_and_grad_from_state(fn)

        def body(_, carry):
            x, st = carry
            v, g = vg(x, state=st)
            u, st = opt.update(g, st, x, value=v, grad=g, value_fn=fn)
            xn = optax.apply_updates(x, u)
            okk = jnp.all(jnp.isfinite(xn))
            return jnp.where(okk, xn, x), st

        x, _ = jax.lax.fori_loop(0, iters, body, (xi, opt.init(xi)))
        return x

    # lax.map, not vmap: a vmapped L-BFGS loop runs its line search's branches for every
    # point and risks the XLA CPU hang described in jaxlrl/latent/fit.py:make_fit
    return jax.lax.map(lambda a: one(*a), (ystd, x0))


_opt_project_jit = jax.jit(_opt_project, static_argnums=3)


@jax.jit
def _nearest_latent(model: LatentModel, ystd):
    d2 = sqdist(ystd, model.arrays.y)
    return model.arrays.x[jnp.argmin(d2, axis=1)]


def project(model: LatentModel, y, *, iters: int = 50) -> jax.Array:
    """Out-of-sample projection of poses to latent points.

    Back-constrained models use their mapping ``x* = k_bc(y*, Y) A``; ``pca`` models the
    linear PCA map; the others minimise the negative log predictive density of ``y*`` plus
    the unit prior over ``x*`` (L-BFGS, ``iters`` steps, from the latent of the nearest
    training frame), with the model fixed.

    Args:
      model: a fitted model.
      y: ``[M, D]`` poses in data units.
      iters: optimisation steps (optimisation-based projection only).

    Returns:
      ``[M, Q]`` latent points.
    """
    a = model.arrays
    y = jnp.asarray(y, a.x.dtype)
    chex.assert_rank(y, 2)
    chex.assert_axis_dimension(y, 1, a.y.shape[1])
    if not bool(jnp.all(jnp.isfinite(y))):
        raise JaxlrlError("poses to project contain NaN/inf", field="y")
    ystd = model.standardise(y)
    kind = kind_of(model.spec)
    if kind.back_constraint:
        return jax.jit(bc_project)(model, ystd)
    if kind.linear_projection:
        coef, *_ = jnp.linalg.lstsq(a.y, a.x)
        return ystd @ coef
    x0 = _nearest_latent(model, ystd)
    return _opt_project_jit(model, ystd, x0, int(iters))


# ---------------------------------------------------------------------------------------
# the latent grid


def grid_points(x, *, shape=(50, 40), margin=0.1):
    """Grid axes and points ``[S, 2]`` over the bounding box of ``x [N, 2]`` plus a margin
    (a fraction of the box size on every side)."""
    x = np.asarray(x)
    lo, hi = x.min(axis=0), x.max(axis=0)
    span = np.maximum(hi - lo, 1e-9)
    lo, hi = lo - margin * span, hi + margin * span
    gx = np.linspace(lo[0], hi[0], int(shape[0]))
    gy = np.linspace(lo[1], hi[1], int(shape[1]))
    pts = np.stack(np.meshgrid(gx, gy, indexing="ij"), axis=-1).reshape(-1, 2)
    return gx, gy, pts
