"""Building, caching and failing to build the native GP-likelihood kernel."""
import os
import warnings

import jax
import jaxlib
import numpy as np
import pytest

from jaxlrl.latent import native
from jaxlrl.latent.kernels import gp_nll_callback, gp_nll_xla

NATIVE_OFF = os.environ.get(native.DISABLE_ENV) == "0"


@pytest.mark.skipif(NATIVE_OFF, reason="native kernel disabled")
def test_build_is_cached_by_source_and_compiler(tmp_path, monkeypatch):
    monkeypatch.setenv(native.CACHE_ENV, str(tmp_path))
    path = native._build(jax.ffi.include_dir(), jaxlib.__version__)
    assert path.parent == tmp_path and path.is_file()
    stamp = path.stat().st_mtime_ns
    assert native._build(jax.ffi.include_dir(), jaxlib.__version__) == path  # no rebuild
    assert path.stat().st_mtime_ns == stamp
    assert [p.name for p in tmp_path.iterdir()] == [path.name]  # no temporary left behind
    other = native._build(jax.ffi.include_dir(), "0.0.0")  # another jaxlib: another build
    assert other != path and other.is_file()


@pytest.mark.parametrize("cxx, expected", [("/nonexistent/c++", "cannot run the C++ compiler"),
                                           ("false", "failed on gp_ffi.cc")])
def test_unbuildable_kernel_falls_back_with_a_reason(tmp_path, monkeypatch, cxx, expected):
    monkeypatch.setattr(native, "_state", {})  # forget this process's loaded kernel
    monkeypatch.setenv(native.CACHE_ENV, str(tmp_path))
    monkeypatch.setenv("CXX", cxx)
    monkeypatch.delenv(native.DISABLE_ENV, raising=False)
    with pytest.warns(RuntimeWarning, match="native GP kernel unavailable"):
        assert native.load() is None
    assert expected in native.status()
    assert not native.active()
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # said once, not on every call
        assert native.load() is None
    assert list(tmp_path.iterdir()) == []  # the failed build left nothing


def test_disable_switch(monkeypatch):
    monkeypatch.setattr(native, "_state", {})
    monkeypatch.setenv(native.DISABLE_ENV, "0")
    with pytest.warns(RuntimeWarning, match="JAXLRL_NATIVE=0"):
        assert native.load() is None


def test_callback_route_is_the_fallback_and_matches_xla():
    rng = np.random.default_rng(0)
    a = rng.normal(size=(30, 30))
    k, r = a @ a.T / 30 + np.eye(30), rng.normal(size=(30, 3))
    v1, g1 = jax.value_and_grad(gp_nll_callback, argnums=(0, 1))(k, r)
    v2, g2 = jax.value_and_grad(gp_nll_xla, argnums=(0, 1))(k, r)
    np.testing.assert_allclose(v1, v2, rtol=1e-12)
    for x, y in zip(g1, g2):
        np.testing.assert_allclose(x, y, rtol=1e-9, atol=1e-12)


@pytest.mark.skipif(NATIVE_OFF, reason="native kernel disabled")
def test_side_by_side_pair_leaves_openblas_thread_count_alone():
    """OpenBLAS's thread count is process-wide: after a side-by-side pair (one BLAS thread
    per likelihood) SciPy's own LAPACK must be back on its usual count."""
    from jaxlrl.latent.kernels import gp_nll_pair

    lib = native.load()
    if not lib.thread_control:
        pytest.skip("SciPy's BLAS has no openblas_set_num_threads_local")
    setter, before = native._openblas_thread_control()
    rng = np.random.default_rng(1)
    a = rng.normal(size=(80, 80))
    k = a @ a.T / 80 + np.eye(80)
    jax.block_until_ready(jax.jit(jax.grad(lambda k: sum(gp_nll_pair(k, k[:, :3], k, k[:, :2]))))(k))
    assert native._openblas_thread_control()[1] == before
