"""GPDM objective against NumPy; GPDM vs GPLVM on a 3-cycle dataset."""

import jax.numpy as jnp
import numpy as np
import pytest
from jax.test_util import check_grads

from jaxlrl.latent import FitConfig, continuity_metrics, fit, predict
from jaxlrl.latent.gpdm import KAPPA, dynamics_indices, gpdm_objective
from jaxlrl.latent.gplvm import GPParams
from jaxlrl.latent.kernels import DynParams, RBFParams
from jaxlrl.latent.synthetic import cycles_dataset

L2PI = np.log(2 * np.pi)


def _nll(k, r):
    n, d = r.shape
    return (
        0.5 * d * np.linalg.slogdet(k)[1]
        + 0.5 * np.trace(np.linalg.solve(k, r) @ r.T)
        + 0.5 * n * d * L2PI
    )


def np_gpdm(x, lky, lkx, lw, y, starts, lam, order, velocity, jitter):
    """Independent NumPy evaluation of Wang et al. 2008 eqs. 6-16 (log-parameter priors)."""
    n, d = y.shape
    th, al, w = np.exp(lky), np.exp(lkx), np.exp(lw)
    d2 = ((x[:, None] - x[None]) ** 2).sum(-1)
    ky = th[0] * np.exp(-0.5 * th[1] * d2) + np.eye(n) / th[3] + jitter * np.eye(n)
    ly = _nll(ky, y * w) - n * np.sum(np.log(w))
    ends = list(starts[1:]) + [n]
    xin, xout, xs = [], [], []
    for s, e in zip(starts, ends):
        seq = x[s:e]
        xs.extend(seq[:order])
        for t in range(order, e - s):
            xin.append(np.concatenate([seq[t - order + i] for i in range(order)]))
            xout.append(seq[t] - seq[t - 1] if velocity else seq[t])
    xin, xout, xs = np.array(xin), np.array(xout), np.array(xs)
    m = len(xin)
    d2 = ((xin[:, None] - xin[None]) ** 2).sum(-1)
    kx = (
        al[0] * np.exp(-0.5 * al[1] * d2)
        + al[2] * xin @ xin.T
        + np.eye(m) / al[3]
        + jitter * np.eye(m)
    )
    lx = _nll(kx, xout) + 0.5 * np.sum(xs**2) + 0.5 * xs.size * L2PI
    prior = (
        np.log(th[0])
        + np.log(th[1])
        + np.log(th[3])
        + np.sum(np.log(al))
        + np.sum(w**2) / (2 * KAPPA**2)
    )
    return ly + lam * lx + prior


def _setup(rng, n=14, q=2, d=5):
    p = GPParams(
        x=jnp.asarray(rng.normal(size=(n, q))),
        ky=RBFParams(*jnp.log(jnp.asarray([1.1, 0.9, 0.01, 40.0]))),
        kx=DynParams(*jnp.log(jnp.asarray([0.8, 1.2, 0.2, 30.0]))),
        log_w=jnp.asarray(0.1 * rng.normal(size=d)),
    )
    return p, rng.normal(size=(n, d)), np.array([0, 5, 9])


@pytest.mark.parametrize("order,velocity", [(1, False), (1, True), (2, False)])
def test_gpdm_objective_matches_numpy(order, velocity):
    rng = np.random.default_rng(order + 2 * velocity)
    p, y, starts = _setup(rng)
    in_idx, start_idx = dynamics_indices(starts, y.shape[0], order)
    assert len(in_idx) == y.shape[0] - order * len(starts)
    got = gpdm_objective(
        p,
        jnp.asarray(y),
        jnp.asarray(in_idx),
        jnp.asarray(start_idx),
        lam=2.5,
        order=order,
        velocity=velocity,
        jitter=1e-6,
    )
    want = np_gpdm(*(np.asarray(a) for a in p), y, starts, 2.5, order, velocity, 1e-6)
    np.testing.assert_allclose(got, want, rtol=1e-11)


def test_gpdm_objective_gradients():
    rng = np.random.default_rng(7)
    p, y, starts = _setup(rng)
    in_idx, start_idx = dynamics_indices(starts, y.shape[0], 1)

    def f(p):
        return gpdm_objective(
            p, jnp.asarray(y), jnp.asarray(in_idx), jnp.asarray(start_idx), lam=2.5, jitter=1e-6
        )

    check_grads(f, (p,), order=1, modes=("rev",), eps=1e-5)


def _purity(x, labels, k=5):
    d2 = ((x[:, None] - x[None]) ** 2).sum(-1)
    np.fill_diagonal(d2, np.inf)
    nn = np.argsort(d2, axis=1)[:, :k]
    return float((labels[nn] == labels[:, None]).mean())


@pytest.fixture(scope="module")
def cycle_fits():
    y, s, labels = cycles_dataset(3, 2, 20, 10, seed=0)
    out = {}
    for model in ("gpdm", "gplvm"):
        m, info = fit(y, s, FitConfig(model=model, iters=60))
        x = np.asarray(m.x)
        out[model] = (m, info, continuity_metrics(y, x, s, k=5, Y_rec=np.asarray(predict(m, x)[0])))
    return y, s, labels, out


@pytest.mark.slow
def test_gpdm_separates_cycles_and_is_smoother_than_gplvm(cycle_fits):
    y, s, labels, out = cycle_fits
    m_gpdm, info, met = out["gpdm"]
    assert np.isfinite(info.objective) and info.history[-1] < info.history[0]
    assert _purity(np.asarray(m_gpdm.x), labels) >= 0.95
    met_gplvm = out["gplvm"][2]
    assert met["max_jump_ratio"] < 2.5
    assert met["max_jump_ratio"] < met_gplvm["max_jump_ratio"]
    assert met["trustworthiness"] > 0.95 and met["continuity"] > 0.95
    assert met["rmse"] < 0.1 * y.std()
