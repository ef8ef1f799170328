"""Sparse GPLVM / GPDM (Titsias' collapsed bound): against an independent NumPy evaluation,
against the exact model with the inducing points at the data, finite-difference
gradients, fits, predictions, checkpoints and resume; exact-or-sparse choice and the
up-front memory refusal."""

import importlib
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.test_util import check_grads

from jaxlrl.errors import JaxlrlError
from jaxlrl.latent import (
    FitConfig,
    SparseParams,
    check_memory,
    choose_sparse,
    fit,
    fit_checkpointer,
    load_model,
    memory_needed,
    predict,
    restore_fit_state,
    save_model,
    vfe_nll,
)
from jaxlrl.latent import dynamics_predict as dyn_predict
from jaxlrl.latent.kernels import DYN_THETA0, RBF_THETA0, log_params, rbf_y
from jaxlrl.latent.model import build_model, objective
from jaxlrl.latent.synthetic import cycles_dataset

sparse_mod = importlib.import_module("jaxlrl.latent.sparse")
fit_mod = importlib.import_module("jaxlrl.latent.fit")


@pytest.fixture(scope="module")
def data():
    y, s, _ = cycles_dataset(3, 2, 20, 10, seed=0)
    return y, s


def _numpy_bound(kmm, kmn, knn_diag, r, s2):
    """The bound straight from its definition (dense Q_nn, no Woodbury)."""
    n, d = r.shape
    qnn = kmn.T @ np.linalg.solve(kmm, kmn)
    c = qnn + s2 * np.eye(n)
    _, logdet = np.linalg.slogdet(c)
    quad = np.trace(np.linalg.solve(c, r @ r.T))
    trace = (np.sum(knn_diag) - np.trace(qnn)) / s2
    return 0.5 * d * logdet + 0.5 * quad + 0.5 * n * d * np.log(2 * np.pi) + 0.5 * d * trace


def test_vfe_nll_matches_numpy_definition():
    rng = np.random.default_rng(0)
    x, z = rng.normal(size=(30, 2)), rng.normal(size=(7, 2))
    r = rng.normal(size=(30, 4))
    ky = log_params(RBF_THETA0, jnp.float64)
    kmm = np.asarray(rbf_y(z, z, ky, bias=False, white=False)) + 1e-8 * np.eye(7)
    kmn = np.asarray(rbf_y(z, x, ky, bias=False, white=False))
    got = float(vfe_nll(kmm, kmn, jnp.asarray(30.0), r, jnp.asarray(0.05)))
    ref = _numpy_bound(kmm, kmn, np.ones(30), r, 0.05)
    np.testing.assert_allclose(got, ref, rtol=1e-10)
    # an upper bound on the exact term, tight when Z are the inputs
    kx = np.asarray(rbf_y(x, x, ky, bias=False, white=False))
    exact = _numpy_bound(kx + 1e-10 * np.eye(30), kx, np.ones(30), r, 0.05)
    cov = kx + 0.05 * np.eye(30)
    direct = 0.5 * 4 * np.linalg.slogdet(cov)[1] + 0.5 * np.trace(np.linalg.solve(cov, r @ r.T))
    direct += 0.5 * 30 * 4 * np.log(2 * np.pi)
    np.testing.assert_allclose(exact, direct, rtol=1e-6)
    assert got > direct


def _params(y, s, model, m, cfg_kw=None):
    cfg = FitConfig(model=model, iters=1, sparse=m, **(cfg_kw or {}))
    prep = fit_mod.prepare(y, s, cfg)
    st = fit_mod.initial_state(prep, cfg)
    return prep, jax.tree_util.tree_map(lambda a: a[0], st.loop.params)


@pytest.mark.parametrize("model", ["gplvm", "gpdm"])
def test_inducing_points_at_the_data_give_the_exact_model(data, model, monkeypatch):
    """M = N inducing inputs at the latents (and at the dynamics inputs): objective,
    predictive mean and variance (poses and dynamics) equal the exact model's up to the
    K_mm jitter."""
    monkeypatch.setattr(sparse_mod, "KMM_JITTER", 1e-10)
    y, s = data
    n = y.shape[0]
    prep_e, p_e = _params(y, s, model, 0)
    prep_s, p_s = _params(y, s, model, n)
    # the same latents and hyperparameters; move the exact model off the PCA start
    rng = np.random.default_rng(1)
    x = p_e.x + 0.1 * rng.normal(size=p_e.x.shape)
    p_e = p_e._replace(x=x, ky=p_e.ky._replace(log_beta=jnp.asarray(3.0)))
    x_in = x[np.asarray(prep_s.data.in_idx)] if model == "gpdm" else x
    p_s = SparseParams(*p_e, z_y=x, z_x=x_in if model == "gpdm" else x)
    jit = 1e-8
    v_e = float(objective(p_e, prep_e.data, jit, prep_e.spec))
    v_s = float(objective(p_s, prep_s.data, jit, prep_s.spec))
    np.testing.assert_allclose(v_s, v_e, rtol=1e-5)
    assert v_s >= v_e - 1e-9 * abs(v_e)  # an upper bound, tight here
    m_e = build_model(p_e, prep_e.data, jit, prep_e.spec, prep_e.mean, prep_e.std, s)
    m_s = build_model(p_s, prep_s.data, jit, prep_s.spec, prep_s.mean, prep_s.std, s)
    q = rng.normal(size=(9, 2))
    (mu_e, var_e), (mu_s, var_s) = predict(m_e, q), predict(m_s, q)
    np.testing.assert_allclose(mu_s, mu_e, rtol=2e-4, atol=1e-4)
    np.testing.assert_allclose(var_s, var_e, rtol=1e-4, atol=1e-7)
    if model == "gpdm":
        (dm_e, dv_e), (dm_s, dv_s) = dyn_predict(m_e, q), dyn_predict(m_s, q)
        np.testing.assert_allclose(dm_s, dm_e, rtol=2e-4, atol=1e-4)
        np.testing.assert_allclose(dv_s, dv_e, rtol=1e-4, atol=1e-7)


@pytest.mark.slow
@pytest.mark.parametrize("model", ["gplvm", "gpdm"])
def test_sparse_objective_gradients_match_finite_differences(data, model):
    y, s = data
    prep, p = _params(y[:24], np.array([0, 12]), model, 6)
    rng = np.random.default_rng(2)
    p = p._replace(
        z_y=p.z_y + 0.1 * rng.normal(size=p.z_y.shape),
        z_x=p.z_x + 0.1 * rng.normal(size=p.z_x.shape),
        ky=p.ky._replace(log_beta=jnp.asarray(2.0)),
        kx=log_params(DYN_THETA0, jnp.float64)._replace(log_beta=jnp.asarray(2.0)),
    )

    def f(p):
        return objective(p, prep.data, 1e-6, prep.spec)

    check_grads(f, (p,), order=1, modes=("rev",), atol=1e-4, rtol=1e-4, eps=1e-6)


@pytest.mark.slow
@pytest.mark.parametrize("model", ["gplvm", "gpdm"])
def test_sparse_fit_predicts_checkpoints_and_resumes_bit_identically(data, model, tmp_path):
    y, s = data
    cfg = FitConfig(model=model, iters=40, chunk_iters=20, sparse=15)
    ref, info = fit(y, s, cfg, on_chunk=fit_checkpointer(tmp_path / "a", cfg))
    assert ref.spec.sparse == 15 and ref.arrays.z_y.shape == (15, 2)
    assert np.isfinite(info.objective) and info.history[-1] < info.history[0]
    mean, var = predict(ref, ref.x)
    assert np.all(np.isfinite(np.asarray(mean))) and np.all(np.asarray(var) >= 0)
    rmse = float(np.sqrt(np.mean((np.asarray(mean) - y) ** 2)))
    assert rmse < 0.5 * float(np.std(y))  # reconstructs the data
    save = fit_checkpointer(tmp_path / "b", cfg)

    def stop(st):
        save(st)
        if st.chunk == 1:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        fit(y, s, cfg, on_chunk=stop)
    initial = restore_fit_state(tmp_path / "b", cfg, y, s)
    assert isinstance(initial.loop.params, SparseParams)
    res, res_info = fit(y, s, cfg, initial=initial, on_chunk=save)
    np.testing.assert_array_equal(np.asarray(res.x), np.asarray(ref.x))
    np.testing.assert_array_equal(np.asarray(res.arrays.z_y), np.asarray(ref.arrays.z_y))
    assert res_info.objective == info.objective
    # model checkpoint: the same arrays, bit-identical predictions
    save_model(tmp_path / "m", ref, config=cfg)
    back, meta = load_model(tmp_path / "m")
    assert back.spec.sparse == 15 and isinstance(back.params, SparseParams)
    q = np.random.default_rng(0).normal(size=(5, 2))
    np.testing.assert_array_equal(np.asarray(predict(back, q)[1]), np.asarray(predict(ref, q)[1]))
    if model == "gpdm":
        np.testing.assert_array_equal(
            np.asarray(dyn_predict(back, q)[0]), np.asarray(dyn_predict(ref, q)[0])
        )


def test_exact_or_sparse_is_chosen_from_n_with_a_reason():
    cfg = FitConfig(model="gpdm")
    m, why = choose_sparse(1200, 62, cfg)
    assert m == 0 and "exact" in why and "1200" in why
    m, why = choose_sparse(10_000, 62, cfg)
    assert m == fit_mod.SPARSE_DEFAULT and "10000 frames" in why and "--sparse 0" in why
    assert choose_sparse(10_000, 62, FitConfig(model="bc-gplvm"))[0] == 0
    assert choose_sparse(500, 62, FitConfig(sparse=50)) == (
        50,
        "sparse GP with 50 inducing points (500 frames; --sparse 50 asked for)",
    )
    assert choose_sparse(50_000, 62, FitConfig(sparse=0))[0] == 0


def test_memory_estimate_and_refusal():
    cfg = FitConfig(model="gpdm")
    exact = memory_needed(10_000, 62, 0, cfg)
    sparse = memory_needed(10_000, 62, 200, cfg)
    assert exact > 2 * 5 * 10_000**2 * 8 * 0.99 and sparse < exact / 10
    check_memory(10_000, 62, 200, cfg, available=2**31)  # fits in 2 GB
    with pytest.raises(
        JaxlrlError, match=r"10000 frames: the exact GP needs about .* GB.*--sparse"
    ):
        check_memory(10_000, 62, 0, cfg, available=2**31)


def test_too_large_input_is_refused_before_any_allocation(monkeypatch):
    """200,000 frames with the exact GP: a JaxlrlError naming frames, memory and --sparse,
    raised before the data reach JAX."""
    y = np.random.default_rng(0).normal(size=(200_000, 62))
    calls = []
    monkeypatch.setattr(fit_mod.jnp, "asarray", lambda *a, **k: calls.append(1))
    with pytest.raises(JaxlrlError) as err:
        fit(y, np.array([0]), FitConfig(model="gpdm", sparse=0))
    msg = str(err.value)
    assert "200000 frames" in msg and "GB" in msg and "--sparse" in msg and "available" in msg
    assert not calls


@pytest.mark.parametrize(
    "cfg,match",
    [
        (FitConfig(model="bc-gplvm", sparse=10), "sparse model exists"),
        (FitConfig(model="gpdm", sparse=-1), ">= 0"),
        (FitConfig(model="gpdm", sparse=10_000), "inducing points must lie"),
        (FitConfig(model="gpdm", sparse=2.5), "integer"),
    ],
)
def test_bad_sparse_settings_are_named(data, cfg, match):
    y, s = data
    with pytest.raises(JaxlrlError, match=match):
        fit(y, s, cfg)


def test_vfe_hand_vjp_equals_autodiff_of_the_forward_pass():
    """The hand-written VJP of vfe_nll against JAX's autodiff of the same forward pass."""
    rng = np.random.default_rng(3)
    x, z = rng.normal(size=(40, 2)), rng.normal(size=(7, 2))
    r = jnp.asarray(rng.normal(size=(40, 3)))
    ky = log_params(RBF_THETA0, jnp.float64)
    kmm = rbf_y(z, z, ky, bias=False, white=False) + 1e-3 * jnp.eye(7)
    kmn = rbf_y(z, x, ky, bias=False, white=False)
    args = (kmm, kmn, jnp.asarray(40.0), r, jnp.asarray(0.05))

    def forward(kmm, kmn, kd, r, s):
        _, chol_b, aat, c = sparse_mod._vfe_parts(kmm, kmn, r, s)
        n, d = r.shape
        logdet = n * jnp.log(s) + 2 * jnp.sum(jnp.log(jnp.diagonal(chol_b)))
        quad = jnp.sum(r * r) / s - jnp.sum(c * c)
        return 0.5 * d * (logdet + kd / s - jnp.trace(aat)) + 0.5 * quad + 60 * np.log(2 * np.pi)

    np.testing.assert_allclose(float(vfe_nll(*args)), float(forward(*args)), rtol=1e-12)
    got = jax.jit(jax.grad(vfe_nll, argnums=(0, 1, 2, 3, 4)))(*args)
    ref = list(jax.grad(forward, argnums=(0, 1, 2, 3, 4))(*args))
    ref[0] = 0.5 * (ref[0] + ref[0].T)  # the symmetric gradient (K_mm is symmetric)
    for a, b in zip(got, ref):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-9, atol=1e-10)


def test_fit_config_round_trips_sparse():
    cfg = FitConfig(sparse=200)
    assert FitConfig.from_dict(json.loads(json.dumps(cfg.to_dict()))) == cfg


def _profile_setup(data, log_beta):
    y, s = data
    prep, p = _params(y[:24], np.array([0, 12]), "gpdm", 6, {"w_update": "profile"})
    rng = np.random.default_rng(3)
    return prep, p._replace(
        z_y=p.z_y + 0.1 * rng.normal(size=p.z_y.shape),
        z_x=p.z_x + 0.1 * rng.normal(size=p.z_x.shape),
        ky=p.ky._replace(log_beta=jnp.asarray(log_beta)),
        kx=log_params(DYN_THETA0, jnp.float64)._replace(log_beta=jnp.asarray(2.0)),
    )


def test_sparse_profile_is_the_bound_minimised_over_w(data):
    """``w_update="profile"`` on the sparse GPDM: the objective is the joint objective
    minimised over W numerically, at :func:`sparse_channel_log_w`'s W."""
    import dataclasses

    import scipy.optimize

    from jaxlrl.latent.sparse import sparse_channel_log_w

    prep, p = _profile_setup(data, 2.0)
    joint = dataclasses.replace(prep.spec, w_update="joint")
    got = float(objective(p, prep.data, 1e-6, prep.spec))
    f = jax.jit(lambda lw: objective(p._replace(log_w=lw), prep.data, 1e-6, joint))
    res = scipy.optimize.minimize(
        lambda lw: float(f(jnp.asarray(lw))),
        np.zeros(p.log_w.shape),
        jac=lambda lw: np.asarray(jax.grad(f)(jnp.asarray(lw))),
        method="BFGS",
        options={"gtol": 1e-9},
    )
    np.testing.assert_allclose(got, res.fun, rtol=1e-10)
    lw = sparse_channel_log_w(p, prep.data.y, bias=prep.spec.bias, jitter=1e-6)
    np.testing.assert_allclose(np.asarray(lw), res.x, atol=1e-4)
    np.testing.assert_allclose(float(f(lw)), got, rtol=1e-12)


@pytest.mark.parametrize("floor", [None, 8.0])
def test_sparse_profile_gradient_is_the_total_derivative(data, floor, monkeypatch):
    """The sparse profile's VJP (the bound's at the closed-form W, plus the floor's β term)
    against finite differences. The bound's residual keeps this small problem's channel
    precisions far below 10⁶, so the capped case lowers the floor to 8, where it holds some
    channels and not others."""
    from jaxlrl.latent.sparse import sparse_channel_log_w

    if floor is not None:
        monkeypatch.setattr(sparse_mod, "CHANNEL_PRECISION_MAX", floor)
    prep, p = _profile_setup(data, 2.0)
    lw = np.asarray(sparse_channel_log_w(p, prep.data.y, bias=prep.spec.bias, jitter=1e-6))
    at_floor = np.isclose(2.0 + 2 * lw, np.log(floor or 1e6))
    assert at_floor.any() == (floor is not None) and not at_floor.all()

    def f(p):
        return objective(p, prep.data, 1e-6, prep.spec)

    check_grads(f, (p,), order=1, modes=("rev",), atol=1e-4, rtol=1e-4, eps=1e-6)
