"""Fitting: input validation, vmapped restarts, no retrace, non-finite handling, resume,
BLAS threads set on the host and restored, strict config dicts."""

import dataclasses

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from threadpoolctl import threadpool_info

from jaxlrl.errors import JaxlrlError
from jaxlrl.latent import FitConfig, ModelSpec, fit, fit_checkpointer, restore_fit_state
from jaxlrl.latent.fit import (
    STATUS_NONFINITE,
    initial_state,
    loop_blas_threads,
    make_fit,
    prepare,
    raise_jitter,
    restart_devices,
)
from jaxlrl.latent.synthetic import cycles_dataset

TRACE_EVENT = "/jax/core/compile/jaxpr_trace_duration"


def _blas_counts():
    return [d["num_threads"] for d in threadpool_info() if d["user_api"] == "blas"]


CFG = FitConfig(model="gplvm", iters=60)


@pytest.fixture(scope="module")
def data():
    y, s, _ = cycles_dataset(3, 2, 20, 10, seed=0)
    return y, s


@pytest.mark.parametrize(
    "mutate,match",
    [
        (
            lambda y, s, c: (np.where(np.arange(y.size).reshape(y.shape) == 7, np.nan, y), s, c),
            "non-finite",
        ),
        (
            lambda y, s, c: (np.where(np.arange(y.size).reshape(y.shape) == 3, np.inf, y), s, c),
            "non-finite",
        ),
        (lambda y, s, c: (y[:2], np.array([0]), c), "at least 3 frames"),
        (lambda y, s, c: (y[:, :2], s, c), "smaller than the data dimension"),
        (lambda y, s, c: (y, np.array([0, 1, 20]), FitConfig(model="gpdm")), "needs at least 2"),
        (
            lambda y, s, c: (y, np.array([0, 2, 20]), FitConfig(model="gpdm", dynamics_order=2)),
            "second-order",
        ),
        (lambda y, s, c: (y, np.array([0, 30, 10]), c), "increase strictly"),
        (lambda y, s, c: (y, s, FitConfig(model="gpxx")), "unknown model"),
    ],
)
def test_bad_input_raises_before_tracing(data, mutate, match):
    y, s, c = mutate(*data, CFG)
    with pytest.raises(JaxlrlError, match=match):
        fit(y, s, c)


def test_fit_decreases_objective_and_does_not_retrace(data):
    """The listener is registered before the first fit, which must trace (the positive
    control: a config no other test uses, so nothing is cached); a second fit of an equal
    config traces nothing, and a changed static setting traces again."""
    y, s = data
    cfg = dataclasses.replace(CFG, iters=57)  # unique to this test: the first fit compiles
    traces = []

    def listen(event, duration, **kwargs):
        if event == TRACE_EVENT:
            traces.append(event)

    jax.monitoring.register_event_duration_secs_listener(listen)
    try:
        m1, info1 = fit(y, s, cfg)
        first = len(traces)
        m2, info2 = fit(y, s, cfg)  # a second fit of an equal config traces nothing
        second = len(traces) - first
        fit(y, s, dataclasses.replace(cfg, iters=58))  # a new static setting does trace
        third = len(traces) - first - second
    finally:
        jax.monitoring.unregister_event_duration_listener(listen)
    assert first > 0, "the listener saw no trace of the first fit: the event name is stale"
    assert second == 0
    assert third > 0
    assert info1.objective == info2.objective
    assert info1.history[-1] < info1.history[0] and info1.objective <= info1.history[0]
    assert np.all(np.isfinite(np.asarray(m1.x)))


def test_convergence_window_stops_the_fit(data):
    """The ftol test ends the fit at the first iterate whose objective fell by at most
    ftol · window · |f| over the last window iterations; with ftol = 0 (the positive control)
    the same fit runs on to its cap; the cap still caps."""
    y, s = data
    cfg = FitConfig(model="gplvm", iters=400, ftol=1e-3, gtol=0.0, window=5)
    _, info = fit(y, s, cfg)
    h = info.history
    k = info.n_iters
    assert info.converged and info.stop_reason == "ftol" and 5 <= k < 400
    assert len(h) == k + 1  # every iterate's objective, the converged one last

    def met(j):
        return h[j - 5] - h[j] <= 1e-3 * 5 * max(abs(h[j]), 1.0)

    assert met(k) and not any(met(j) for j in range(5, k))
    _, capped = fit(y, s, dataclasses.replace(cfg, ftol=0.0, iters=k + 3))
    assert not capped.converged and capped.stop_reason == "iteration_cap"
    assert capped.n_iters == k + 3
    np.testing.assert_allclose(capped.history[: k + 1], h, rtol=1e-9)


def test_gradient_test_and_bad_tolerances(data):
    y, s = data
    _, info = fit(y, s, FitConfig(model="gplvm", iters=50, ftol=0.0, gtol=1e9))
    assert info.converged and info.stop_reason == "gtol" and info.n_iters == 0
    for field, value in (("ftol", -1.0), ("gtol", float("nan")), ("window", 0)):
        with pytest.raises(JaxlrlError, match=field) as err:
            fit(y, s, FitConfig(model="gplvm", **{field: value}))
        assert err.value.field == field


def test_vmap_over_restarts_equals_python_loop(data):
    y, s = data
    cfg = CFG
    prep = prepare(y, s, cfg)
    fns = make_fit(cfg, prep.spec)
    keys = jax.random.split(jax.random.key(3), 3)
    states = fns.init_batched(keys, prep.data, jnp.asarray(prep.x0))
    batched = fns.run_batched(states, prep.data, jnp.asarray(8, jnp.int32))
    # conftest's runtime.configure() makes one CPU device per core: on CI's 2 cores the 3
    # restarts are padded to 4 and split over 2 devices (shard_map), each mapping its share
    ndev = restart_devices(3, route=prep.spec.likelihood)
    assert ndev == (1 if prep.spec.likelihood == "lapack" else min(jax.device_count(), 3))
    assert len(batched.value.sharding.device_set) == ndev
    run_one = jax.jit(fns.run)
    for r in range(3):
        one = run_one(
            jax.tree_util.tree_map(lambda a, r=r: a[r], states),
            prep.data,
            jnp.asarray(8, jnp.int32),
        )
        np.testing.assert_allclose(batched.good.x[r], one.good.x, rtol=1e-9, atol=1e-10)
        np.testing.assert_allclose(batched.value[r], one.value, rtol=1e-12)
    # the public fit with restarts picks the best restart by objective
    m, info = fit(y, s, FitConfig(model="gplvm", iters=60, restarts=3))
    assert info.restart_objectives.shape == (3,)
    assert info.objective == pytest.approx(np.min(info.restart_objectives))


def test_cholesky_failure_stops_at_last_good_and_retry_recovers(data):
    y, s = data
    prep = prepare(y, s, CFG)
    fns = make_fit(CFG, prep.spec)
    st = fns.init_batched(jax.random.split(jax.random.key(0), 1), prep.data, jnp.asarray(prep.x0))
    bad = st._replace(jitter=jnp.full((1,), -1e3))  # makes K indefinite: Cholesky fails
    out = fns.run_batched(bad, prep.data, jnp.asarray(5, jnp.int32))
    assert int(out.status[0]) == STATUS_NONFINITE
    np.testing.assert_array_equal(out.good.x, st.params.x)
    assert np.all(np.isfinite(np.asarray(out.params.x)))
    fixed = raise_jitter(fns, out, np.array([True]))
    assert float(fixed.jitter[0]) == pytest.approx(1e-6)
    again = fns.run_batched(fixed, prep.data, jnp.asarray(5, jnp.int32))
    assert int(again.status[0]) != STATUS_NONFINITE and int(again.it[0]) == 5
    assert np.isfinite(float(again.value[0]))


def test_resume_is_bit_identical(data, tmp_path):
    y, s = data
    cfg = FitConfig(model="gplvm", iters=60, chunk_iters=20)
    assert restore_fit_state(tmp_path / "a", cfg, y, s) is None  # nothing to resume yet
    ref, ref_info = fit(y, s, cfg, on_chunk=fit_checkpointer(tmp_path / "a", cfg))
    save = fit_checkpointer(tmp_path / "b", cfg)

    def stop(st):
        save(st)
        if st.chunk == 1:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        fit(y, s, cfg, on_chunk=stop)
    initial = restore_fit_state(tmp_path / "b", cfg, y, s)
    assert initial.chunk == 1 and int(np.max(initial.loop.it)) == 20
    res, res_info = fit(y, s, cfg, initial=initial, on_chunk=save)
    np.testing.assert_array_equal(np.asarray(res.x), np.asarray(ref.x))
    assert res_info.objective == ref_info.objective
    with pytest.raises(JaxlrlError, match="different configuration"):
        restore_fit_state(tmp_path / "b", FitConfig(model="gplvm", iters=61, chunk_iters=20), y, s)


def test_restored_state_does_not_retrace(data, tmp_path):
    """Leaves come back from a checkpoint with their dtypes (no weak types): the jitted
    chunk traces once for a fresh and a restored state."""
    y, s = data
    cfg = FitConfig(model="gplvm", iters=10, chunk_iters=5)
    fit(y, s, cfg, on_chunk=fit_checkpointer(tmp_path, cfg))
    prep = prepare(y, s, cfg)
    fns = make_fit(cfg, prep.spec)
    run = jax.jit(chex.assert_max_traces(lambda st, n: fns.run_batched(st, prep.data, n), n=1))
    until = jnp.asarray(3, jnp.int32)
    run(initial_state(prep, cfg).loop, until)
    run(restore_fit_state(tmp_path, cfg, y, s).loop, until)


@pytest.mark.parametrize("model,restarts", [("gpdm", 1), ("gplvm", 2)])
def test_fit_sets_blas_threads_on_the_host_and_restores_them(data, model, restarts):
    y, s = data
    cfg = FitConfig(model=model, iters=6, chunk_iters=3, restarts=restarts)
    spec = prepare(y, s, cfg).spec
    want = loop_blas_threads(spec, restart_devices(restarts, route=spec.likelihood))
    before = _blas_counts()
    seen = []
    fit(y, s, cfg, on_chunk=lambda st: seen.append(_blas_counts()))
    assert seen and all(c == (before if want is None else [want] * len(before)) for c in seen)
    assert _blas_counts() == before  # the process as the fit found it
    with pytest.raises(KeyboardInterrupt):  # also when the loop is interrupted
        fit(y, s, cfg, on_chunk=lambda st: (_ for _ in ()).throw(KeyboardInterrupt))
    assert _blas_counts() == before


def test_config_dicts_reject_unknown_keys():
    cfg = FitConfig(model="gplvm", likelihood="xla")
    assert FitConfig.from_dict(cfg.to_dict()) == cfg
    with pytest.raises(JaxlrlError, match="unknown FitConfig key.*'itres'"):
        FitConfig.from_dict({"model": "gplvm", "itres": 3})
    spec = ModelSpec(model="gplvm", likelihood="lapack")
    assert ModelSpec.from_dict(spec.to_dict()) == spec
    with pytest.raises(JaxlrlError, match="unknown ModelSpec key.*'lamda'"):
        ModelSpec.from_dict({"lamda": 1.0})
    with pytest.raises(JaxlrlError, match="unknown likelihood route"):
        fit(np.zeros((5, 3)), np.array([0]), FitConfig(likelihood="gpu"))


def test_likelihood_routes_agree(data):
    y, s = data
    infos = {
        impl: fit(y, s, FitConfig(model="gpdm", iters=15, likelihood=impl))[1]
        for impl in ("auto", "lapack", "xla")
    }
    for impl in ("lapack", "xla"):
        assert infos[impl].objective == pytest.approx(infos["auto"].objective, rel=1e-8)


def test_init_beta_sets_the_pose_kernel_start_and_is_validated():
    y, s, _ = cycles_dataset(2, 2, 15, 8, seed=1)
    logs = {}
    for beta in (None, 1.0, 7.5):
        cfg = FitConfig(model="gplvm", iters=3, init_beta=beta)
        st = initial_state(prepare(y, s, cfg), cfg)
        logs[beta] = float(st.loop.params.ky.log_beta[0])
    assert logs[None] == pytest.approx(np.log(100.0))  # the default start is unchanged
    assert logs[1.0] == 0.0 and logs[7.5] == pytest.approx(np.log(7.5))
    for bad in (0.0, -1.0, float("nan"), True):
        with pytest.raises(JaxlrlError, match="init_beta") as err:
            fit(y, s, FitConfig(model="gplvm", iters=3, init_beta=bad))
        assert err.value.field == "init_beta"


def test_gplvm_init_starts_the_gpdm_at_a_gplvm_fits_latents_and_is_validated(data):
    """``init="gplvm"`` (opt-in): the GPDM's first objective is its objective at the latents
    of the short GPLVM fit (``gplvm_start``), not at the PCA start (control); the GPLVM
    start is those of a plain GPLVM fit of ``GPLVM_INIT_ITERS``; refused for a GPLVM."""
    from jaxlrl.latent.fit import GPLVM_INIT_ITERS, gplvm_start

    y, s = data
    cfg = FitConfig(model="gpdm", iters=3, init="gplvm", init_noise=0.0)
    x_gplvm = gplvm_start(y, s, cfg)
    ref, _ = fit(y, s, FitConfig(model="gplvm", iters=GPLVM_INIT_ITERS, init_noise=0.0))
    np.testing.assert_array_equal(x_gplvm, np.asarray(ref.x))
    prep = prepare(y, s, cfg)
    fns = make_fit(cfg, prep.spec)
    keys = jax.random.split(jax.random.key(int(cfg.seed)), 1)
    starts = {}
    for name, x0 in (("gplvm", x_gplvm), ("pca", prep.x0)):
        st = fns.init_batched(keys, prep.data, jnp.asarray(x0))
        starts[name] = float(fns.value(st.params, prep.data, st.jitter)[0])
    _, info = fit(y, s, cfg)
    _, info_pca = fit(y, s, dataclasses.replace(cfg, init="pca_whiten"))
    assert info.history[0] == pytest.approx(starts["gplvm"], rel=1e-12)
    assert info_pca.history[0] == pytest.approx(starts["pca"], rel=1e-12)
    assert abs(starts["gplvm"] - starts["pca"]) > 1e-6 * abs(starts["pca"])
    with pytest.raises(JaxlrlError, match="no dynamics") as err:
        fit(y, s, FitConfig(model="gplvm", iters=3, init="gplvm"))
    assert err.value.field == "init"
