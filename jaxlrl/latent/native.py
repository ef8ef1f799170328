"""The native CPU kernel of the GP likelihood: built, loaded and registered on the host.

``gp_ffi.cc`` (beside this file) holds XLA FFI handlers that evaluate the GP negative
log-likelihood and its gradient in place on XLA's buffers, with recursive blocked
Cholesky / triangular-inverse / ``WᵀW`` routines over SciPy's OpenBLAS (see the comment at
its top). :func:`load` compiles it once per machine with the C++ compiler (``$CXX`` or
``c++``) against the FFI headers that ship with jaxlib, caches the shared library under
``$JAXLRL_CACHE_DIR`` (default ``$XDG_CACHE_HOME/jaxlrl`` or ``~/.cache/jaxlrl``), keyed by
a hash of the source, the compiler command and the jaxlib version, and registers the
handlers. Nothing is linked: the BLAS/LAPACK function pointers are SciPy's
(``scipy.linalg.cython_blas`` / ``cython_lapack``), handed over before registration.

:func:`load` runs on the host, outside any trace: :func:`jaxlrl.latent.likelihood.host_impl`
calls it when a fit resolves its likelihood route. Its result is cached for the process
(``functools.cache``), so ``JAXLRL_NATIVE`` is read once. When the build is impossible (no
compiler, no headers, ``JAXLRL_NATIVE=0``), :func:`load` returns ``None``, the route
``"auto"`` resolves to ``"lapack"`` (``jax.pure_callback`` over SciPy's LAPACK
``potrf``/``potri`` — correct, 1.1–1.5× slower at N = 1200), and the reason is kept in
:func:`status` and given once as a ``RuntimeWarning``. The kernel never changes the BLAS
thread count (see :func:`jaxlrl.latent.likelihood.blas_threads`).
"""

from __future__ import annotations

import ctypes
import functools
import os
import sys
import warnings
from dataclasses import dataclass
from pathlib import Path

import jaxlib
import numpy as np
from scipy.linalg import cython_blas, cython_lapack

from jaxlrl.errors import JaxlrlError
from jaxlrl.nativebuild import (
    CACHE_ENV,
    DISABLE_ENV,
    NativeUnavailable,
    build_library,
    cache_dir,
    load_library,
    native_disabled,
)

__all__ = [
    "NativeLib",
    "NativeUnavailable",
    "load",
    "load_result",
    "build",
    "build_and_load",
    "native_disabled",
    "status",
    "cache_dir",
    "DISABLE_ENV",
    "CACHE_ENV",
]

#: Set to ``0`` to keep the native kernel off (route ``"auto"`` then resolves to ``"lapack"``).
#: Folder for the compiled library.

SOURCE = Path(__file__).with_name("gp_ffi.cc")
TARGET_VALUE_GRAD = "jaxlrl_gp_value_grad"
TARGET_VALUE = "jaxlrl_gp_value"
TARGET_PAIR_VALUE_GRAD = "jaxlrl_gp_pair_value_grad"
TARGET_PAIR_VALUE = "jaxlrl_gp_pair_value"
TARGET_VALUE_GRAD_PACKED = "jaxlrl_gp_value_grad_packed"
TARGET_RBF_VJP = "jaxlrl_rbf_vjp"
TARGETS = (
    TARGET_VALUE_GRAD,
    TARGET_VALUE,
    TARGET_PAIR_VALUE_GRAD,
    TARGET_PAIR_VALUE,
    TARGET_VALUE_GRAD_PACKED,
    TARGET_RBF_VJP,
)
BLAS_ORDER = (
    ("lapack", "dpotrf"),
    ("lapack", "dtrtri"),
    ("lapack", "dlauum"),
    ("blas", "dtrsm"),
    ("blas", "dtrmm"),
    ("blas", "dsyrk"),
    ("blas", "dsymm"),
)


@dataclass(frozen=True)
class NativeLib:
    """The loaded library: the path it came from and its recursive routines, which work in
    place on an F-ordered float64 square array's lower triangle (for tests and the
    benchmark floor)."""

    path: Path
    cdll: ctypes.CDLL

    def _call(self, name: str, a: np.ndarray) -> int:
        square = a.ndim == 2 and a.shape[0] == a.shape[1]
        if a.dtype != np.float64 or not square or not a.flags.f_contiguous:
            raise JaxlrlError(
                f"{name} expects a square F-ordered float64 array, got "
                f"{a.dtype} {a.shape} (F-contiguous: {a.flags.f_contiguous})",
                field="a",
            )
        fn = getattr(self.cdll, name)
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


@functools.cache
def load_result() -> tuple[NativeLib | None, str]:
    """``(library, "")`` or ``(None, reason)``: :func:`build_and_load` once per process (the
    one cache of this module; tests call ``load_result.cache_clear()``). Warns once with the
    reason when the kernel cannot be had."""
    try:
        return build_and_load(), ""
    except NativeUnavailable as e:
        warnings.warn(
            f"jaxlrl: native GP kernel unavailable ({e}); the GP likelihood uses "
            "the slower pure_callback route",
            RuntimeWarning,
            stacklevel=3,
        )
        return None, str(e)


def load() -> NativeLib | None:
    """The loaded native kernel, built on the first call in this process; ``None`` when it
    cannot be (the reason: :func:`status`). Call on the host, outside any trace."""
    return load_result()[0]


def status() -> str:
    """``"loaded from PATH"``, ``"not built: REASON"``, or ``"not tried"``."""
    if load_result.cache_info().currsize == 0:
        return "not tried"
    lib, why = load_result()
    return f"loaded from {lib.path}" if lib is not None else f"not built: {why}"


def _compiler_command(include_dir: str, out: Path) -> list[str]:
    cxx = os.environ.get("CXX", "c++")
    return [
        cxx,
        "-O2",
        "-std=c++17",
        "-shared",
        "-fPIC",
        "-pthread",
        "-w",
        "-I",
        include_dir,
        str(SOURCE),
        "-o",
        str(out),
    ]


def build(include_dir: str, jaxlib_version: str) -> Path:
    """The shared library for these headers and jaxlib version: from the cache folder, else
    compiled into it (atomically; :func:`jaxlrl.nativebuild.build_library`). Raises
    :class:`NativeUnavailable`."""
    return build_library(
        SOURCE,
        lambda out: _compiler_command(include_dir, out),
        (jaxlib_version.encode(), sys.platform.encode()),
    )


def _capsule_pointer(capsule) -> int:
    api = ctypes.pythonapi
    api.PyCapsule_GetName.restype = ctypes.c_char_p
    api.PyCapsule_GetName.argtypes = [ctypes.py_object]
    api.PyCapsule_GetPointer.restype = ctypes.c_void_p
    api.PyCapsule_GetPointer.argtypes = [ctypes.py_object, ctypes.c_char_p]
    return api.PyCapsule_GetPointer(capsule, api.PyCapsule_GetName(capsule))


def build_and_load() -> NativeLib:
    """Builds (or finds) the library, loads it, registers its FFI targets with XLA and hands
    it SciPy's BLAS/LAPACK (:func:`jaxlrl.nativebuild.load_library`); uncached (see
    :func:`load`). Raises :class:`NativeUnavailable`."""
    path, cdll = load_library(
        SOURCE, _compiler_command, (jaxlib.__version__.encode(), sys.platform.encode()), TARGETS
    )
    mods = {"lapack": cython_lapack, "blas": cython_blas}
    try:
        ptrs = [_capsule_pointer(mods[m].__pyx_capi__[name]) for m, name in BLAS_ORDER]
    except (KeyError, AttributeError) as e:
        raise NativeUnavailable(
            f"SciPy does not export {e} through cython_blas/cython_lapack"
        ) from e
    cdll.jaxlrl_set_blas.argtypes = [ctypes.c_void_p] * len(ptrs)
    cdll.jaxlrl_set_blas.restype = ctypes.c_int
    if cdll.jaxlrl_set_blas(*ptrs) != 0:
        raise NativeUnavailable("a SciPy BLAS/LAPACK pointer was null")
    return NativeLib(path, cdll)
