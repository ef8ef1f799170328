"""Back-constrained GPLVM: objective vs NumPy, gradients, projection of training frames."""

import jax.numpy as jnp
import numpy as np
from jax.test_util import check_grads

from jaxlrl.latent import FitConfig, fit, project
from jaxlrl.latent.backconstraint import bc_kernel, bc_objective, default_bc_gamma
from jaxlrl.latent.gplvm import GPParams
from jaxlrl.latent.kernels import DynParams, RBFParams
from jaxlrl.latent.synthetic import cycles_dataset


def test_bc_objective_matches_numpy():
    rng = np.random.default_rng(0)
    n, q, d = 8, 2, 4
    y = rng.normal(size=(n, d))
    gamma = default_bc_gamma(y)
    a = rng.normal(size=(n, q))
    lky = np.log([1.0, 0.7, 0.02, 25.0])
    p = GPParams(
        x=jnp.asarray(a),
        ky=RBFParams(*jnp.asarray(lky)),
        kx=DynParams(*jnp.zeros(4)),
        log_w=jnp.zeros(d),
    )
    kbc = bc_kernel(jnp.asarray(y), jnp.asarray(y), gamma)
    got = bc_objective(p, jnp.asarray(y), kbc, jitter=1e-6)
    dy2 = ((y[:, None] - y[None]) ** 2).sum(-1)
    x = np.exp(-0.5 * gamma * dy2) @ a
    th = np.exp(lky)
    k = (
        th[0] * np.exp(-0.5 * th[1] * ((x[:, None] - x[None]) ** 2).sum(-1))
        + th[2]
        + np.eye(n) / th[3]
        + 1e-6 * np.eye(n)
    )
    want = (
        0.5 * d * np.linalg.slogdet(k)[1]
        + 0.5 * np.trace(np.linalg.solve(k, y @ y.T))
        + 0.5 * n * d * np.log(2 * np.pi)
        + 0.5 * np.sum(x**2)
        + 0.5 * x.size * np.log(2 * np.pi)
    )
    np.testing.assert_allclose(got, want, rtol=1e-11)
    check_grads(
        lambda p: bc_objective(p, jnp.asarray(y), kbc, jitter=1e-6),
        (p,),
        order=1,
        modes=("rev",),
        eps=1e-5,
    )


def test_bc_projection_of_training_frames_lands_on_their_latents():
    y, s, _ = cycles_dataset(3, 2, 20, 10, seed=0)
    m, info = fit(y, s, FitConfig(model="bc-gplvm", iters=60))
    x = np.asarray(m.x)
    xp = np.asarray(project(m, y))
    span = x.max(0) - x.min(0)
    assert np.max(np.abs(xp - x) / span) < 1e-8  # the back-constraint is exact on training data
    # a slightly perturbed frame lands close to its frame's latent
    rng = np.random.default_rng(1)
    xq = np.asarray(project(m, y + 0.01 * y.std(0) * rng.normal(size=y.shape)))
    assert np.median(np.linalg.norm(xq - x, axis=1)) < 0.05 * np.linalg.norm(span)
