"""The native CPU kernel of the GP likelihood: built on first use, loaded, registered with XLA.

``gp_ffi.cc`` (beside this file) holds XLA FFI handlers that evaluate the GP negative
log-likelihood and its gradient in place on XLA's buffers, with recursive blocked
Cholesky / triangular-inverse / ``WᵀW`` routines over SciPy's OpenBLAS (see the comment at
its top). :func:`load` compiles it once per machine with the C++ compiler (``$CXX`` or
``c++``) against the FFI headers that ship with jaxlib, caches the shared library under
``$JAXLRL_CACHE_DIR`` (default ``$XDG_CACHE_HOME/jaxlrl`` or ``~/.cache/jaxlrl``), keyed by
a hash of the source, the compiler command and the jaxlib version, and registers the
handlers. Nothing is linked: the BLAS/LAPACK function pointers are SciPy's
(``scipy.linalg.cython_blas`` / ``cython_lapack``), handed over before registration.

When the build is impossible (no compiler, no headers, ``JAXLRL_NATIVE=0``), :func:`load`
returns ``None`` and :mod:`jaxlrl.latent.kernels` keeps its ``jax.pure_callback`` route over
SciPy's LAPACK ``potrf``/``potri`` — correct, 1.1–1.5× slower at N = 1200 (GPLVM–GPDM). The reason
is kept in :func:`status` and given once as a ``RuntimeWarning``.
"""
from __future__ import annotations

import contextlib
import ctypes
import hashlib
import os
import subprocess
import sys
import tempfile
import threading
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = ["NativeLib", "load", "active", "disabled", "blas_threads", "current_blas_threads",
           "reset_blas_threads", "status", "cache_dir", "DISABLE_ENV", "CACHE_ENV"]

#: Set to ``0`` to keep the native kernel off (the ``pure_callback`` route is used).
DISABLE_ENV = "JAXLRL_NATIVE"
#: Folder for the compiled library.
CACHE_ENV = "JAXLRL_CACHE_DIR"

SOURCE = Path(__file__).with_name("gp_ffi.cc")
TARGET_VALUE_GRAD = "jaxlrl_gp_value_grad"
TARGET_VALUE = "jaxlrl_gp_value"
TARGET_PAIR_VALUE_GRAD = "jaxlrl_gp_pair_value_grad"
TARGET_PAIR_VALUE = "jaxlrl_gp_pair_value"
_BLAS_ORDER = (("lapack", "dpotrf"), ("lapack", "dtrtri"), ("lapack", "dlauum"),
               ("blas", "dtrsm"), ("blas", "dtrmm"), ("blas", "dsyrk"), ("blas", "dsymm"))
_BUILD_TIMEOUT_S = 300

_lock = threading.Lock()
_state: dict = {}
_trace_ctx = threading.local()  # disabled() depth and blas_threads() setting, per thread


@dataclass(frozen=True)
class NativeLib:
    """The loaded library: the path it came from and its recursive routines, which work in
    place on an F-ordered float64 square array's lower triangle (for tests and the
    benchmark floor)."""

    path: Path
    _cdll: ctypes.CDLL
    #: whether the handlers can set OpenBLAS's per-thread thread count (``blas_threads``)
    thread_control: bool = False

    def _call(self, name: str, a: np.ndarray) -> int:
        square = a.ndim == 2 and a.shape[0] == a.shape[1]
        if a.dtype != np.float64 or not square or not a.flags.f_contiguous:
            raise ValueError(f"{name} expects a square F-ordered float64 array, got "
                             f"{a.dtype} {a.shape} (F-contiguous: {a.flags.f_contiguous})")
        fn = getattr(self._cdll, name)
        fn.argtypes, fn.restype = [ctypes.c_void_p, ctypes.c_int], ctypes.c_int
        return int(fn(a.ctypes.data, a.shape[0]))

    def potrf(self, a: np.ndarray) -> int:
        """Lower Cholesky factor in place; returns LAPACK's ``info`` (0 on success)."""
        return self._call("jaxlrl_potrf", a)

    def trtri(self, a: np.ndarray) -> int:
        """Inverse of the lower triangle in place; returns LAPACK's ``info``."""
        return self._call("jaxlrl_trtri", a)

    def lauum(self, a: np.ndarray) -> int:
        """``WᵀW`` of the lower triangle ``W``, in place (lower triangle)."""
        return self._call("jaxlrl_lauum", a)


def cache_dir() -> Path:
    """``$JAXLRL_CACHE_DIR``, else ``$XDG_CACHE_HOME/jaxlrl``, else ``~/.cache/jaxlrl``."""
    env = os.environ.get(CACHE_ENV)
    if env:
        return Path(env).expanduser()
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg).expanduser() if xdg else Path.home() / ".cache") / "jaxlrl"


def status() -> str:
    """``"loaded from PATH"``, ``"not built: REASON"``, or ``"not tried"``."""
    if "lib" not in _state:
        return "not tried"
    lib = _state["lib"]
    return f"loaded from {lib.path}" if lib is not None else f"not built: {_state['why']}"


def load() -> NativeLib | None:
    """Builds (once per machine), loads and registers the native kernel; ``None`` when it
    cannot (the reason: :func:`status`). Safe to call often and from several threads."""
    if "lib" in _state:
        return _state["lib"]
    with _lock:
        if "lib" not in _state:
            try:
                lib, why = _load(), ""
            except _Unavailable as e:
                lib, why = None, str(e)
                warnings.warn(f"jaxlrl: native GP kernel unavailable ({why}); the GP "
                              "likelihood uses the slower pure_callback route",
                              RuntimeWarning, stacklevel=3)
            _state["lib"], _state["why"] = lib, why
    return _state["lib"]


def active() -> bool:
    """Whether GP likelihoods traced now use the native kernel (loaded, not :func:`disabled`)."""
    return not getattr(_trace_ctx, "depth", 0) and load() is not None


@contextlib.contextmanager
def disabled():
    """Within the block (this thread), newly traced GP likelihoods take the
    ``pure_callback`` route; functions compiled before are unaffected. For benchmarks and
    tests that compare the two CPU routes."""
    _trace_ctx.depth = getattr(_trace_ctx, "depth", 0) + 1
    try:
        yield
    finally:
        _trace_ctx.depth -= 1


@contextlib.contextmanager
def blas_threads(n: int):
    """Within the block (this thread), newly traced GP likelihoods run their BLAS calls on
    ``n`` OpenBLAS threads (0: OpenBLAS's own setting). For code that runs several
    likelihoods at once on different XLA devices (:func:`jaxlrl.latent.fit.make_fit`'s
    sharded restarts); ignored when SciPy's BLAS lacks ``openblas_set_num_threads_local``."""
    old = getattr(_trace_ctx, "threads", 0)
    _trace_ctx.threads = int(n)
    try:
        yield
    finally:
        _trace_ctx.threads = old


def reset_blas_threads() -> None:
    """Puts OpenBLAS's (process-wide) thread count back to what it was when the kernel was
    loaded; :func:`jaxlrl.latent.fit.make_fit`'s sharded restarts call it when they end."""
    lib = _state.get("lib")
    if lib is not None:
        lib._cdll.jaxlrl_reset_blas_threads()


def current_blas_threads() -> int:
    """The :func:`blas_threads` setting in force for this thread (0: none)."""
    return getattr(_trace_ctx, "threads", 0)


class _Unavailable(Exception):
    pass


def _compiler_command(include_dir: str, out: Path) -> list[str]:
    cxx = os.environ.get("CXX", "c++")
    return [cxx, "-O2", "-std=c++17", "-shared", "-fPIC", "-pthread", "-w", "-I", include_dir,
            str(SOURCE), "-o", str(out)]


def _build(include_dir: str, jaxlib_version: str) -> Path:
    key_cmd = " ".join(_compiler_command(include_dir, Path("OUT")))
    digest = hashlib.sha256()
    for part in (SOURCE.read_bytes(), key_cmd.encode(), jaxlib_version.encode(),
                 sys.platform.encode()):
        digest.update(part)
        digest.update(b"\0")
    name = f"gp_ffi-{digest.hexdigest()[:16]}.so"
    # the cache folder, else a per-user temporary one (read-only home, sandboxes)
    uid = getattr(os, "getuid", lambda: 0)()
    folders = [cache_dir(), Path(tempfile.gettempdir()) / f"jaxlrl-{uid}"]
    for folder in folders:
        if (folder / name).is_file():
            return folder / name
    errors = []
    for folder in folders:
        try:
            folder.mkdir(parents=True, exist_ok=True)
            fd, tmp_name = tempfile.mkstemp(prefix=".gp_ffi-", suffix=".so", dir=folder)
            os.close(fd)
            break
        except OSError as e:
            errors.append(f"{folder}: {e}")
    else:
        raise _Unavailable(f"no writable build folder ({'; '.join(errors)}; set {CACHE_ENV})")
    tmp = Path(tmp_name)
    cmd = _compiler_command(include_dir, tmp)
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=_BUILD_TIMEOUT_S)
    except (OSError, subprocess.TimeoutExpired) as e:
        tmp.unlink(missing_ok=True)
        raise _Unavailable(f"cannot run the C++ compiler {cmd[0]!r}: {e} (set CXX)") from e
    if proc.returncode != 0:
        tmp.unlink(missing_ok=True)
        tail = (proc.stderr or proc.stdout).strip().splitlines()[-5:]
        raise _Unavailable(f"{cmd[0]} failed on {SOURCE.name} (exit {proc.returncode}): "
                           + " | ".join(tail))
    path = folder / name
    os.replace(tmp, path)  # atomic: concurrent builders each publish a complete file
    return path


def _capsule_pointer(capsule) -> int:
    api = ctypes.pythonapi
    api.PyCapsule_GetName.restype = ctypes.c_char_p
    api.PyCapsule_GetName.argtypes = [ctypes.py_object]
    api.PyCapsule_GetPointer.restype = ctypes.c_void_p
    api.PyCapsule_GetPointer.argtypes = [ctypes.py_object, ctypes.c_char_p]
    return api.PyCapsule_GetPointer(capsule, api.PyCapsule_GetName(capsule))


def _load() -> NativeLib:
    if os.environ.get(DISABLE_ENV, "1").strip().lower() in ("0", "false", "no", "off"):
        raise _Unavailable(f"{DISABLE_ENV}={os.environ[DISABLE_ENV]}")
    import jax
    import jaxlib
    from scipy.linalg import cython_blas, cython_lapack

    include_dir = jax.ffi.include_dir()
    if not (Path(include_dir) / "xla" / "ffi" / "api" / "ffi.h").is_file():
        raise _Unavailable(f"no XLA FFI headers under {include_dir}")
    path = _build(include_dir, jaxlib.__version__)
    try:
        cdll = ctypes.CDLL(str(path))
    except OSError as e:
        raise _Unavailable(f"cannot load {path}: {e}") from e
    mods = {"lapack": cython_lapack, "blas": cython_blas}
    try:
        ptrs = [_capsule_pointer(mods[m].__pyx_capi__[name]) for m, name in _BLAS_ORDER]
    except (KeyError, AttributeError) as e:
        raise _Unavailable(f"SciPy does not export {e} through cython_blas/cython_lapack") from e
    set_threads, default_threads = _openblas_thread_control()
    cdll.jaxlrl_set_blas.argtypes = [ctypes.c_void_p] * (len(ptrs) + 1) + [ctypes.c_int]
    cdll.jaxlrl_set_blas.restype = ctypes.c_int
    if cdll.jaxlrl_set_blas(*ptrs, set_threads, default_threads) != 0:
        raise _Unavailable("a SciPy BLAS/LAPACK pointer was null")
    for target in (TARGET_VALUE_GRAD, TARGET_VALUE, TARGET_PAIR_VALUE_GRAD, TARGET_PAIR_VALUE):
        jax.ffi.register_ffi_target(target, jax.ffi.pycapsule(getattr(cdll, target)),
                                    platform="cpu")
    return NativeLib(path, cdll, thread_control=set_threads is not None)




def _openblas_thread_control() -> tuple[int | None, int]:
    """``(address of openblas_set_num_threads_local, OpenBLAS's current thread count)`` in
    SciPy's bundled OpenBLAS (the one behind ``cython_blas`` in PyPI wheels), or
    ``(None, 0)`` for other BLAS builds."""
    import scipy

    libs = Path(scipy.__file__).resolve().parent.parent / "scipy.libs"
    for cand in sorted(libs.glob("libscipy_openblas*.so*")):
        try:
            lib = ctypes.CDLL(str(cand))
            setter = lib.openblas_set_num_threads_local
            getter = getattr(lib, "scipy_openblas_get_num_threads", None) or getattr(
                lib, "openblas_get_num_threads")
        except (OSError, AttributeError):
            continue
        getter.restype = ctypes.c_int
        return ctypes.cast(setter, ctypes.c_void_p).value, int(getter())
    return None, 0
