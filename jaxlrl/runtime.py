"""Process-level JAX/XLA settings applied by entry points (CLI, tests, experiment scripts).

XLA's CPU runtime can wedge (all worker threads parked on futexes, forever) when executing
vmapped while-loops with linear algebra — we hit it in vmapped GP restarts on jaxlib 0.10.2.
The cure was structural: restarts run as ``lax.map`` (:func:`jaxlrl.latent.fit.make_fit`).
``--xla_cpu_multi_thread_eigen=false`` (reported to remove a similar hang, PyAutoFit
#1528/#1530) and synchronous CPU dispatch (jax-ml/jax#25861) did not cure ours alone; they
stay set as precautions (at N = 1200 a Cholesky plus triangular solves took the same time
with and without the Eigen flag). Entry points call
:func:`configure` before the first computation; library import never does.

``configure`` also makes one XLA CPU device per core (restarts and learner batches are
split over them in one compiled call), and keeps glibc's allocator from returning every
large block to the kernel (:func:`tune_malloc`): with glibc's defaults each ``N×N``
buffer (11.5 MB at N = 1200) is a fresh ``mmap`` whose first touch page-faults — a third
of a GPLVM objective+gradient evaluation at N = 1200 went to page faults when the
likelihood still handed its matrices to LAPACK through host callbacks (the fallback route
of :mod:`jaxlrl.latent.kernels`).
"""

from __future__ import annotations

import os

SAFE_XLA_FLAGS = ("--xla_cpu_multi_thread_eigen=false",)
DEVICE_COUNT_FLAG = "--xla_force_host_platform_device_count"
MAX_CPU_DEVICES = 16


#: Caps :func:`cpu_cores` (a sweep's Ray worker sets it to the CPUs its task requested).
CPUS_ENV = "JAXLRL_CPUS"


def cpu_cores() -> int:
    """Cores this process may run on (its affinity mask, else ``os.cpu_count()``), at most
    ``$JAXLRL_CPUS`` when that is set."""
    try:
        n = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        n = os.cpu_count() or 1
    cap = os.environ.get(CPUS_ENV, "")
    return max(1, min(n, int(cap))) if cap.isdigit() and int(cap) > 0 else n


#: ``mallopt`` parameters (glibc ``malloc.h``) and the values :func:`tune_malloc` sets.
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3
MMAP_THRESHOLD = 32 * 2**20  # glibc's maximum for 64-bit; blocks below come from the heap
TRIM_THRESHOLD = 1 * 2**30  # keep up to 1 GiB of freed heap for reuse


def tune_malloc() -> bool:
    """Serves blocks below 32 MiB from the reusable heap instead of fresh ``mmap`` pages
    (glibc only; returns whether it applied). Environment settings of
    ``MALLOC_MMAP_THRESHOLD_``/``MALLOC_TRIM_THRESHOLD_`` win."""
    if "MALLOC_MMAP_THRESHOLD_" in os.environ or "MALLOC_TRIM_THRESHOLD_" in os.environ:
        return False
    try:
        import ctypes

        libc = ctypes.CDLL(None)
        ok = libc.mallopt(_M_MMAP_THRESHOLD, MMAP_THRESHOLD)
        ok = ok and libc.mallopt(_M_TRIM_THRESHOLD, TRIM_THRESHOLD)
        return bool(ok)
    except (OSError, AttributeError):  # not glibc
        return False


def configure() -> None:
    """Adds :data:`SAFE_XLA_FLAGS` and one XLA CPU device per core (at most
    :data:`MAX_CPU_DEVICES`) to ``XLA_FLAGS`` (kept if the user set them otherwise), turns
    off asynchronous dispatch on CPU (``jax_cpu_enable_async_dispatch``) and applies
    :func:`tune_malloc` (see the module docstring).

    The CPU devices let batched work run side by side in one compiled call: fit restarts
    (:func:`jaxlrl.latent.fit.make_fit`) and learner batches (:func:`jaxlrl.rl.run_batch`)
    are split over them; everything else runs on device 0 as before."""
    flags = os.environ.get("XLA_FLAGS", "")
    wanted = SAFE_XLA_FLAGS + (f"{DEVICE_COUNT_FLAG}={min(cpu_cores(), MAX_CPU_DEVICES)}",)
    for flag in wanted:
        name = flag.split("=")[0]
        if name not in flags:
            flags = f"{flags} {flag}".strip()
    os.environ["XLA_FLAGS"] = flags
    tune_malloc()
    import jax

    jax.config.update("jax_cpu_enable_async_dispatch", False)
