"""Fitting: input validation, vmapped restarts, no retrace, non-finite handling, resume."""
import numpy as np
import jax
import jax.numpy as jnp
import pytest

from jaxlrl.errors import JaxlrlError
from jaxlrl.latent import FitConfig, fit
from jaxlrl.latent.fit import STATUS_NONFINITE, _retry, make_fit, prepare, restart_devices
from jaxlrl.latent.synthetic import cycles_dataset

CFG = FitConfig(model="gplvm", iters=60)


@pytest.fixture(scope="module")
def data():
    y, s, _ = cycles_dataset(3, 2, 20, 10, seed=0)
    return y, s


@pytest.mark.parametrize("mutate,match", [
    (lambda y, s, c: (np.where(np.arange(y.size).reshape(y.shape) == 7, np.nan, y), s, c), "non-finite"),
    (lambda y, s, c: (np.where(np.arange(y.size).reshape(y.shape) == 3, np.inf, y), s, c), "non-finite"),
    (lambda y, s, c: (y[:2], np.array([0]), c), "at least 3 frames"),
    (lambda y, s, c: (y[:, :2], s, c), "smaller than the data dimension"),
    (lambda y, s, c: (y, np.array([0, 1, 20]), FitConfig(model="gpdm")), "needs at least 2"),
    (lambda y, s, c: (y, np.array([0, 2, 20]), FitConfig(model="gpdm", dynamics_order=2)), "second-order"),
    (lambda y, s, c: (y, np.array([0, 30, 10]), c), "increase strictly"),
    (lambda y, s, c: (y, s, FitConfig(model="gpxx")), "unknown model"),
])
def test_bad_input_raises_before_tracing(data, mutate, match):
    y, s, c = mutate(*data, CFG)
    with pytest.raises(JaxlrlError, match=match):
        fit(y, s, c)


def test_fit_decreases_objective_and_does_not_retrace(data):
    y, s = data
    m1, info1 = fit(y, s, CFG)
    fns = make_fit(CFG, prepare(y, s, CFG).spec)
    sizes = (fns.run_batched._cache_size(), fns.init_batched._cache_size(), fns.value._cache_size())
    m2, info2 = fit(y, s, CFG)
    assert (fns.run_batched._cache_size(), fns.init_batched._cache_size(), fns.value._cache_size()) == sizes
    assert info1.objective == info2.objective
    assert info1.history[-1] < info1.history[0] and info1.objective <= info1.history[0]
    assert np.all(np.isfinite(np.asarray(m1.x)))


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
    ndev = restart_devices(3)
    assert ndev == min(jax.device_count(), 3)
    assert len(batched.value.sharding.device_set) == ndev
    run_one = jax.jit(fns.run)
    for r in range(3):
        one = run_one(jax.tree_util.tree_map(lambda a: a[r], states), prep.data, jnp.asarray(8, jnp.int32))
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
    fixed = _retry(fns, out, np.array([True]))
    assert float(fixed.jitter[0]) == pytest.approx(1e-6)
    again = fns.run_batched(fixed, prep.data, jnp.asarray(5, jnp.int32))
    assert int(again.status[0]) != STATUS_NONFINITE and int(again.it[0]) == 5
    assert np.isfinite(float(again.value[0]))


def test_resume_is_bit_identical(data, tmp_path):
    y, s = data
    cfg = FitConfig(model="gplvm", iters=60, chunk_iters=20)
    ref, ref_info = fit(y, s, cfg, checkpoint_dir=tmp_path / "a")

    def stop(i, state):
        if i == 1:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        fit(y, s, cfg, checkpoint_dir=tmp_path / "b", callback=stop)
    res, res_info = fit(y, s, cfg, checkpoint_dir=tmp_path / "b", resume=True)
    np.testing.assert_array_equal(np.asarray(res.x), np.asarray(ref.x))
    assert res_info.objective == ref_info.objective
    with pytest.raises(JaxlrlError, match="different configuration"):
        fit(y, s, FitConfig(model="gplvm", iters=61, chunk_iters=20), checkpoint_dir=tmp_path / "b", resume=True)
