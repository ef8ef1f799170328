"""Building, caching and failing to build the native GP-likelihood kernel."""

import os
import warnings

import jax
import jaxlib
import numpy as np
import pytest

from jaxlrl.latent import native
from jaxlrl.latent.likelihood import gp_nll

NATIVE_OFF = os.environ.get(native.DISABLE_ENV) == "0"


@pytest.fixture
def fresh_loader():
    """Forgets this process's loaded kernel before and after the test (the loader's cache)."""
    native.load_result.cache_clear()
    yield
    native.load_result.cache_clear()


@pytest.mark.skipif(NATIVE_OFF, reason="native kernel disabled")
def test_build_is_cached_by_source_and_compiler(tmp_path, monkeypatch):
    monkeypatch.setenv(native.CACHE_ENV, str(tmp_path))
    path = native.build(jax.ffi.include_dir(), jaxlib.__version__)
    assert path.parent == tmp_path and path.is_file()
    stamp = path.stat().st_mtime_ns
    assert native.build(jax.ffi.include_dir(), jaxlib.__version__) == path  # no rebuild
    assert path.stat().st_mtime_ns == stamp
    assert [p.name for p in tmp_path.iterdir()] == [path.name]  # no temporary left behind
    other = native.build(jax.ffi.include_dir(), "0.0.0")  # another jaxlib: another build
    assert other != path and other.is_file()


@pytest.mark.parametrize(
    "cxx, expected",
    [("/nonexistent/c++", "cannot run the C++ compiler"), ("false", "failed on gp_ffi.cc")],
)
def test_unbuildable_kernel_falls_back_with_a_reason(
    tmp_path, monkeypatch, fresh_loader, cxx, expected
):
    monkeypatch.setenv(native.CACHE_ENV, str(tmp_path))
    monkeypatch.setenv("CXX", cxx)
    monkeypatch.delenv(native.DISABLE_ENV, raising=False)
    assert native.status() == "not tried"
    with pytest.warns(RuntimeWarning, match="native GP kernel unavailable"):
        assert native.load() is None
    assert expected in native.status()
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # said once, not on every call
        assert native.load() is None
    assert list(tmp_path.iterdir()) == []  # the failed build left nothing


def test_disable_switch(monkeypatch, fresh_loader):
    monkeypatch.setenv(native.DISABLE_ENV, "0")
    with pytest.warns(RuntimeWarning, match="JAXLRL_NATIVE=0"):
        assert native.load() is None
    from jaxlrl.latent.likelihood import host_impl

    assert host_impl("auto") == "lapack"  # what the switch makes "auto" mean


def test_callback_route_is_the_fallback_and_matches_xla():
    rng = np.random.default_rng(0)
    a = rng.normal(size=(30, 30))
    k, r = a @ a.T / 30 + np.eye(30), rng.normal(size=(30, 3))
    v1, g1 = jax.value_and_grad(lambda k, r: gp_nll(k, r, impl="lapack"), argnums=(0, 1))(k, r)
    v2, g2 = jax.value_and_grad(lambda k, r: gp_nll(k, r, impl="xla"), argnums=(0, 1))(k, r)
    np.testing.assert_allclose(v1, v2, rtol=1e-12)
    for x, y in zip(g1, g2):
        np.testing.assert_allclose(x, y, rtol=1e-9, atol=1e-12)


@pytest.mark.skipif(NATIVE_OFF, reason="native kernel disabled")
def test_kernel_leaves_openblas_thread_count_alone():
    """OpenBLAS's thread count is process-wide (SciPy's and the user's): the kernel itself
    never changes it, with or without the side-by-side pair."""
    from threadpoolctl import threadpool_info

    from jaxlrl.latent.likelihood import gp_nll_pair

    def counts():
        return [d["num_threads"] for d in threadpool_info() if d["user_api"] == "blas"]

    assert native.load() is not None
    before = counts()
    rng = np.random.default_rng(1)
    a = rng.normal(size=(80, 80))
    k = a @ a.T / 80 + np.eye(80)
    for side_by_side in (True, False):
        f = jax.jit(
            jax.grad(
                lambda k, s=side_by_side: sum(gp_nll_pair(k, k[:, :3], k, k[:, :2], side_by_side=s))
            )
        )
        jax.block_until_ready(f(k))
        assert counts() == before
