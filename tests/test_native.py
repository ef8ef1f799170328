"""Building, caching and failing to build the native GP-likelihood kernel."""

import ctypes
import hashlib
import os
import shutil
import stat
import subprocess
import tempfile
import warnings
from pathlib import Path

import jax
import jaxlib
import numpy as np
import pytest

from jaxlrl import nativebuild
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
    names = sorted(p.name for p in tmp_path.iterdir())  # no temporary left behind
    assert names == [path.name, path.name + nativebuild.HASH_SUFFIX]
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


# ---- trusted places only (nativebuild): a planted library is never loaded

_GENUINE = 'extern "C" int jaxlrl_probe(void) { return 1; }\n'
_PLANTED = 'extern "C" int jaxlrl_probe(void) { return 666; }\n'


def _cc(source, out: Path) -> list[str]:
    return [os.environ.get("CXX", "c++"), "-shared", "-fPIC", "-w", str(source), "-o", str(out)]


def _probe(path: Path) -> int:
    return int(ctypes.CDLL(str(path)).jaxlrl_probe())


@pytest.fixture
def build_env(tmp_path, monkeypatch):
    """A source, and the two build folders pointed into ``tmp_path``."""
    if shutil.which(os.environ.get("CXX", "c++")) is None:
        pytest.skip("no C++ compiler")
    src = tmp_path / "probe.cc"
    src.write_text(_GENUINE)
    cache, tmp = tmp_path / "cache", tmp_path / "tmp"
    tmp.mkdir(mode=0o700)
    monkeypatch.setenv(nativebuild.CACHE_ENV, str(cache))
    monkeypatch.setattr(tempfile, "tempdir", str(tmp))
    return src, cache, tmp / f"jaxlrl-{os.getuid()}"


def _plant(folder: Path, name: str, tmp_path: Path, *, uid: int, mode: int) -> None:
    """A library of the expected name (and a matching hash record) that says 666."""
    folder.mkdir(parents=True, exist_ok=True)
    bad = tmp_path / "planted.cc"
    bad.write_text(_PLANTED)
    subprocess.run(_cc(bad, folder / name), check=True)
    (folder / (name + nativebuild.HASH_SUFFIX)).write_text(
        hashlib.sha256((folder / name).read_bytes()).hexdigest()
    )
    for p in (folder, folder / name, folder / (name + nativebuild.HASH_SUFFIX)):
        os.chown(p, uid, uid)
        os.chmod(p, mode)


def test_trusted_build_records_its_hash_and_is_reused(build_env):
    src, cache, _ = build_env
    path = nativebuild.build_library(src, lambda out: _cc(src, out), (b"k",))
    assert path.parent == cache and _probe(path) == 1
    assert stat.S_IMODE(cache.stat().st_mode) == 0o700
    record = path.with_name(path.name + nativebuild.HASH_SUFFIX)
    assert record.read_text().strip() == hashlib.sha256(path.read_bytes()).hexdigest()
    stamp = path.stat().st_mtime_ns
    assert nativebuild.build_library(src, lambda out: _cc(src, out), (b"k",)) == path
    assert path.stat().st_mtime_ns == stamp


@pytest.mark.skipif(os.getuid() != 0, reason="needs root to simulate another user (chown)")
def test_planted_library_in_a_world_writable_folder_is_not_loaded(build_env, tmp_path):
    """Another user's 0777 folder holding a library of the expected name (with a matching
    hash record) is skipped, with one line; the kernel is built in the trusted folder."""
    src, cache, tmp = build_env
    first = nativebuild.build_library(src, lambda out: _cc(src, out), (b"k",))
    name = first.name
    shutil.rmtree(cache)
    _plant(cache, name, tmp_path, uid=12345, mode=0o777)
    with pytest.warns(RuntimeWarning, match="owned by uid 12345"):
        path = nativebuild.build_library(src, lambda out: _cc(src, out), (b"k",))
    assert path.parent == tmp and _probe(path) == 1


@pytest.mark.skipif(os.getuid() != 0, reason="needs root to simulate another user (chown)")
def test_planted_file_in_a_trusted_folder_is_rebuilt(build_env, tmp_path):
    src, cache, _ = build_env
    name = nativebuild.build_library(src, lambda out: _cc(src, out), (b"k",)).name
    (cache / name).unlink()
    _plant(cache, name, tmp_path, uid=12345, mode=0o755)
    os.chown(cache, os.getuid(), os.getgid())
    os.chmod(cache, 0o700)
    with pytest.warns(RuntimeWarning, match="not by this user"):
        path = nativebuild.build_library(src, lambda out: _cc(src, out), (b"k",))
    assert path == cache / name and _probe(path) == 1 and path.stat().st_uid == os.getuid()


def test_library_not_matching_its_hash_is_rebuilt(build_env):
    src, _, _ = build_env
    path = nativebuild.build_library(src, lambda out: _cc(src, out), (b"k",))
    with open(path, "r+b") as fh:  # one byte changed after the build
        fh.seek(100)
        b = fh.read(1)
        fh.seek(100)
        fh.write(bytes([b[0] ^ 0xFF]))
    with pytest.warns(RuntimeWarning, match="does not match its recorded SHA-256"):
        again = nativebuild.build_library(src, lambda out: _cc(src, out), (b"k",))
    assert again == path and _probe(again) == 1


def test_no_trusted_folder_means_no_kernel(build_env):
    src, cache, tmp = build_env
    for folder in (cache, tmp):
        folder.mkdir(mode=0o700)
        os.chmod(folder, 0o777)
    with pytest.raises(nativebuild.NativeUnavailable, match="no trusted build folder"):
        nativebuild.build_library(src, lambda out: _cc(src, out), (b"k",))
