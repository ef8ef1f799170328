"""Back-constrained GPLVM: latents as a smooth function of the data, ``X = K_bc(Y, Y) A``.

Shape legend: ``N`` frames, ``M`` new frames, ``D`` channels, ``Q`` latent dims.

References:
  Lawrence & Quiñonero-Candela, "Local distance preservation in the GP-LVM through back
  constraints", ICML 2006 (§3, RBF back-constraint).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from jaxlrl.latent.gplvm import GPParams, obs_nll, x_prior_nll
from jaxlrl.latent.kernels import sqdist

__all__ = ["default_bc_gamma", "bc_kernel", "bc_latents", "bc_objective"]


def default_bc_gamma(y: np.ndarray) -> float:
    """Back-constraint inverse squared width: ``1 / median ‖y_i − y_j‖²`` over pairs."""
    y = np.asarray(y, dtype=np.float64)
    sq = np.sum(y * y, axis=1)
    d2 = np.maximum(sq[:, None] + sq[None, :] - 2.0 * y @ y.T, 0.0)
    iu = np.triu_indices(y.shape[0], k=1)
    med = float(np.median(d2[iu])) if iu[0].size else 1.0
    return 1.0 / max(med, 1e-12)


def bc_kernel(ya: jax.Array, yb: jax.Array, gamma: float) -> jax.Array:
    """RBF back-constraint kernel ``exp(−γ/2 ‖y − y'‖²)``, ``[N, M]``."""
    return jnp.exp(-0.5 * gamma * sqdist(ya, yb))


def bc_latents(a: jax.Array, kbc: jax.Array) -> jax.Array:
    """Latents ``X = K_bc A`` ``[N, Q]`` from weights ``a [N, Q]`` and ``kbc [N, N]``."""
    return kbc @ a


def bc_objective(
    params: GPParams,
    y: jax.Array,
    kbc: jax.Array,
    *,
    bias: bool = True,
    x_prior: bool = True,
    jitter: jax.Array | float = 1e-8,
    impl: str = "auto",
) -> jax.Array:
    """GPLVM objective at the back-constrained latents ``X = K_bc A`` (``params.x`` is A).

    References:
      Lawrence & Quiñonero-Candela 2006, eq. (4) with Lawrence 2005, eq. (6).
    """
    x = bc_latents(params.x, kbc)
    value = obs_nll(x, params.ky, None, y, bias=bias, jitter=jitter, impl=impl)
    if x_prior:
        value = value + x_prior_nll(x)
    return value
