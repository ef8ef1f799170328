"""GPDM objective against NumPy; GPDM vs GPLVM on a 3-cycle dataset."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.test_util import check_grads

from jaxlrl.latent import FitConfig, continuity_metrics, fit, predict
from jaxlrl.latent.gpdm import (
    CHANNEL_PRECISION_MAX,
    KAPPA,
    channel_log_w,
    dynamics_indices,
    gpdm_objective,
)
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


# --- the channel scales W: the per-channel noise floor and the closed form ("profile") ---


def _objective(p, y, starts, **kw):
    in_idx, start_idx = dynamics_indices(starts, y.shape[0], 1)
    return gpdm_objective(
        p, jnp.asarray(y), jnp.asarray(in_idx), jnp.asarray(start_idx), lam=2.5, jitter=1e-6, **kw
    )


def _np_args(p):
    return [np.asarray(a) for a in p]


def test_the_noise_floor_caps_each_channel_precision():
    """``β w_d² ≤ CHANNEL_PRECISION_MAX``: a channel past it counts as one at the cap."""
    rng = np.random.default_rng(3)
    p, y, starts = _setup(rng)
    log_w = np.asarray(p.log_w).copy()
    log_w[[1, 3]] = [9.0, 12.0]  # β w² = 40 e^18, 40 e^24: past the floor
    p = p._replace(log_w=jnp.asarray(log_w))
    cap = 0.5 * (np.log(CHANNEL_PRECISION_MAX) - np.log(40.0))
    x, lky, lkx, _ = _np_args(p)
    want = np_gpdm(x, lky, lkx, np.minimum(log_w, cap), y, starts, 2.5, 1, False, 1e-6)
    np.testing.assert_allclose(_objective(p, y, starts), want, rtol=1e-11)
    eff = channel_log_w(p, jnp.asarray(y), bias=False, jitter=1e-6)
    np.testing.assert_allclose(np.log(40.0) + 2 * np.asarray(eff)[[1, 3]], np.log(1e6))


def test_profile_is_the_objective_minimised_over_w():
    """``w_update="profile"``: the objective at the closed-form W is the minimum over W of
    the NumPy objective (found numerically), and no other W is lower."""
    import scipy.optimize

    rng = np.random.default_rng(4)
    p, y, starts = _setup(rng)
    x, lky, lkx, _ = _np_args(p)
    got = float(_objective(p, y, starts, w_update="profile"))
    res = scipy.optimize.minimize(
        lambda lw: np_gpdm(x, lky, lkx, lw, y, starts, 2.5, 1, False, 1e-6),
        np.zeros(y.shape[1]),
        method="BFGS",
        options={"gtol": 1e-10},
    )
    np.testing.assert_allclose(got, res.fun, rtol=1e-10)
    lw = channel_log_w(p, jnp.asarray(y), bias=False, jitter=1e-6, w_update="profile")
    np.testing.assert_allclose(np.asarray(lw), res.x, atol=1e-5)
    for shift in (-0.05, 0.05):
        assert got < np_gpdm(x, lky, lkx, np.asarray(lw) + shift, y, starts, 2.5, 1, False, 1e-6)


@pytest.mark.parametrize("log_beta", [np.log(40.0), np.log(3e5)])
def test_profile_gradient_is_the_total_derivative(log_beta):
    """The profile's gradient (the partial one at the closed-form W, plus the cap's β
    dependence for channels at the floor) matches finite differences of the profile
    itself; at β = 3·10⁵ the floor binds on some channels."""
    rng = np.random.default_rng(5)
    p, y, starts = _setup(rng)
    p = p._replace(ky=p.ky._replace(log_beta=jnp.asarray(log_beta)))
    # three smooth channels of X (fitted closely: large closed-form w), two noise channels
    y[:, :3] = np.sin(np.asarray(p.x) @ rng.normal(size=(2, 3)))
    lw = channel_log_w(p, jnp.asarray(y), bias=False, jitter=1e-6, w_update="profile")
    at_floor = np.isclose(log_beta + 2 * np.asarray(lw), np.log(CHANNEL_PRECISION_MAX))
    assert at_floor.any() == (log_beta > 10)

    def f(p):
        return _objective(p, y, starts, w_update="profile")

    check_grads(f, (p,), order=1, modes=("rev",), eps=1e-5)


def test_w_update_is_checked_and_stored():
    from jaxlrl.errors import JaxlrlError
    from jaxlrl.latent import load_model, save_model

    y, s, _ = cycles_dataset(3, 2, 20, 10, seed=0)
    for cfg, says in (
        (FitConfig(model="gplvm", w_update="profile"), "has none"),
        (FitConfig(w_update="closed"), "expected one of"),
    ):
        with pytest.raises(JaxlrlError, match=says) as e:
            fit(y, s, cfg)
        assert e.value.field == "w_update"
    m, info = fit(y, s, FitConfig(iters=40, w_update="profile"))
    assert np.isfinite(info.objective) and m.spec.w_update == "profile"
    want = channel_log_w(
        m.params, m.arrays.y, bias=False, jitter=m.arrays.jitter, w_update="profile"
    )
    np.testing.assert_allclose(np.asarray(m.params.log_w), np.asarray(want), rtol=1e-9)
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        save_model(d + "/m", m, config=FitConfig(iters=40, w_update="profile"))
        back, _ = load_model(d + "/m")
    assert back.spec.w_update == "profile"
    np.testing.assert_array_equal(np.asarray(back.params.log_w), np.asarray(m.params.log_w))


def test_profile_agrees_on_every_route():
    """The closed-form-W objective and gradient are the same on the native, LAPACK and XLA
    routes, and its W is :func:`channel_log_w`'s (one factorisation there, another here)."""
    rng = np.random.default_rng(6)
    p, y, starts = _setup(rng)
    y[:, :3] = np.sin(np.asarray(p.x) @ rng.normal(size=(2, 3)))
    p = p._replace(ky=p.ky._replace(log_beta=jnp.asarray(np.log(3e5))))
    vals, grads = [], []
    for impl in ("auto", "lapack", "xla"):
        v, g = jax.value_and_grad(
            lambda p, impl=impl: _objective(p, y, starts, w_update="profile", impl=impl)
        )(p)
        vals.append(float(v))
        grads.append(np.concatenate([np.ravel(a) for a in jax.tree_util.tree_leaves(g)]))
    np.testing.assert_allclose(vals, vals[0], rtol=1e-11)
    for g in grads[1:]:
        np.testing.assert_allclose(g, grads[0], rtol=1e-8, atol=1e-8)
    lw = channel_log_w(p, jnp.asarray(y), bias=False, jitter=1e-6, w_update="profile")
    x, lky, lkx, _ = _np_args(p)
    want = np_gpdm(x, lky, lkx, np.asarray(lw), y, starts, 2.5, 1, False, 1e-6)
    np.testing.assert_allclose(vals[0], want, rtol=1e-11)


def test_profile_restarts_run_batched():
    """Restarts of a ``profile`` fit run batched in one compiled call (vmap over the
    likelihood pair, its custom VJP and the closed form): every restart ends finite, from
    its own start, and the best one wins."""
    y, s, _ = cycles_dataset(3, 2, 20, 10, seed=0)
    cfg = FitConfig(iters=15, w_update="profile", restarts=3, init_noise=0.05)
    _, info = fit(y, s, cfg)
    assert np.all(np.isfinite(info.restart_objectives))
    assert info.objective == pytest.approx(np.min(info.restart_objectives), rel=1e-12)
    assert len(set(np.round(info.restart_objectives, 6))) == 3  # three different starts
