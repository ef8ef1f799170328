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


#: Share of the kernel's limit on a process's memory mappings (``vm.max_map_count``) at
#: which :func:`release_compiled_programs` drops JAX's compiled programs (constant).
MAP_SHARE = 0.5


def memory_maps() -> tuple[int, int] | None:
    """``(mappings this process holds, the kernel's limit vm.max_map_count)``, or ``None``
    where ``/proc`` does not tell (not Linux)."""
    try:
        with open("/proc/sys/vm/max_map_count") as f:
            limit = int(f.read())
        with open("/proc/self/maps", "rb") as f:
            return sum(1 for _ in f), limit
    except (OSError, ValueError):
        return None


def release_compiled_programs(share: float = MAP_SHARE) -> bool:
    """Drops JAX's compiled programs (``jax.clear_caches()``) once this process holds more
    than ``share`` of the kernel's limit on memory mappings; returns whether it did.

    Each CPU executable keeps about six mappings of its own (code, read-only data, data)
    for as long as JAX's caches hold it. A process that compiles thousands of programs —
    the test suite, a long notebook, many fits of different shapes — reaches
    ``vm.max_map_count`` (65 530 by default); the next ``mmap`` then fails and XLA aborts
    or crashes while compiling or serialising, far from the cause. Programs dropped here
    compile again on their next call."""
    maps = memory_maps()
    if maps is None or maps[0] <= share * maps[1]:
        return False
    import gc

    import jax

    jax.clear_caches()
    gc.collect()
    return True


#: ``JAX_PLATFORMS`` names jaxlib knows (a known name whose plugin is missing is named by
#: JAX itself when the backend starts; see :func:`check_backend`).
KNOWN_PLATFORMS = ("cpu", "cuda", "gpu", "rocm", "tpu", "metal")


def _user_xla_flags() -> list[str]:
    """The ``XLA_FLAGS`` tokens the user set beyond the ones :func:`configure` adds."""
    ours = {f.split("=")[0] for f in (*SAFE_XLA_FLAGS, DEVICE_COUNT_FLAG)}
    return [t for t in os.environ.get("XLA_FLAGS", "").split() if t.split("=")[0] not in ours]


def check_environment() -> None:
    """Refuses environment settings that would otherwise end the process deep inside a
    library: an unknown ``MPLBACKEND``, a ``JAX_PLATFORMS`` entry jaxlib does not know, or
    an ``XLA_FLAGS`` flag XLA does not know (XLA aborts the process on one; the user's
    extra flags are tried in a short child process first). Call before :func:`configure`.

    Raises:
      JaxlrlError: naming the variable and what was expected.
    """
    from jaxlrl.errors import JaxlrlError

    backend = os.environ.get("MPLBACKEND", "")
    if backend and backend.lower() != "agg":
        try:  # matplotlib checks MPLBACKEND when it is imported
            import matplotlib.rcsetup

            matplotlib.rcsetup.validate_backend(backend)
        except ValueError:
            raise JaxlrlError(
                f"{backend!r} is not a matplotlib backend; unset it or use Agg "
                "(figures are written to files)",
                field="MPLBACKEND",
            ) from None
    platforms = [p.strip() for p in os.environ.get("JAX_PLATFORMS", "").split(",") if p.strip()]
    unknown = [p for p in platforms if p.lower() not in KNOWN_PLATFORMS]
    if unknown:
        raise JaxlrlError(
            f"unknown platform(s) {', '.join(unknown)}; expected a comma-separated list of "
            f"{', '.join(KNOWN_PLATFORMS)} (or unset it)",
            field="JAX_PLATFORMS",
        )
    extra = _user_xla_flags()
    if extra:
        _probe_xla_flags(extra)


def _probe_xla_flags(flags: list[str]) -> None:
    """Starts XLA's CPU backend with ``flags`` in a child process; raises with XLA's own
    complaint if it refuses them."""
    import subprocess
    import sys

    from jaxlrl.errors import JaxlrlError

    env = {**os.environ, "XLA_FLAGS": " ".join(flags), "JAX_PLATFORMS": "cpu"}
    try:
        res = subprocess.run(
            [sys.executable, "-c", "import jax; jax.devices()"],
            env=env,
            capture_output=True,
            text=True,
            timeout=120,
        )
    except (OSError, subprocess.TimeoutExpired) as err:
        raise JaxlrlError(f"cannot try the XLA flags: {err}", field="XLA_FLAGS") from None
    if res.returncode != 0:
        lines = [ln for ln in res.stderr.strip().splitlines() if ln.strip()]
        said = next((ln for ln in lines if "XLA_FLAGS" in ln), lines[-1] if lines else "")
        said = said.split("] ", 1)[-1].strip()
        raise JaxlrlError(
            f"XLA refuses these flags ({said[:300]}); fix or unset XLA_FLAGS", field="XLA_FLAGS"
        )


def check_backend() -> None:
    """Starts JAX's backend when ``JAX_PLATFORMS`` is set, turning its failure (a platform
    whose plugin is not installed) into one line. Call after :func:`configure`.

    Raises:
      JaxlrlError: naming ``JAX_PLATFORMS`` and JAX's reason.
    """
    if not os.environ.get("JAX_PLATFORMS", "").strip():
        return
    import jax

    from jaxlrl.errors import JaxlrlError

    try:
        jax.devices()
    except RuntimeError as err:
        first = (str(err).strip().splitlines() or [""])[0]
        raise JaxlrlError(f"JAX cannot start: {first[:300]}", field="JAX_PLATFORMS") from None


#: ``1`` turns on :func:`claim_cores` in sweep workers (off by default: see there).
PIN_ENV = "JAXLRL_PIN_CORES"
#: Open lock files of the cores this process claimed (held until it exits).
_CLAIMED: list = []


def _core_lock_dir():
    import tempfile
    from pathlib import Path

    d = Path(tempfile.gettempdir()) / f"jaxlrl-cores-{os.getuid()}"
    d.mkdir(mode=0o700, exist_ok=True)
    return d


def claim_cores(n: int) -> tuple[int, ...] | None:
    """Pins this process (every thread it has and will start) to ``n`` cores no other
    process that called this claims; returns them, or ``None`` where it did not pin.

    A Ray task that requests ``n`` CPUs otherwise runs on every core of the machine: jaxlib
    sizes its thread pools to the cores a process may use, so a "1-CPU" sweep worker alone
    on a 2-core machine also keeps part of the second core busy, and beside other workers
    it competes with them for theirs.
    Pinned before its first computation, a task uses the CPUs it requested and its pools
    have that many threads. Claims are ``flock`` s on one file per core in
    ``$TMPDIR/jaxlrl-cores-<uid>/`` (per machine, so the nodes of a Ray cluster on one host
    share them), released when the process ends, however it ends.

    Off unless ``$JAXLRL_PIN_CORES`` is ``1``: XLA's results depend in their last digits
    on the size of those pools, so pinned sweep cells would no longer equal the study
    scripts run in an ordinary process digit for digit (``tests/test_sweep_studies.py``).
    ``experiments/bench_sweep.py`` measures both ways (docs/sweep.md).

    Not pinned: ``$JAXLRL_PIN_CORES`` is not ``1``, ``n`` is not below the cores this process
    may use, fewer than ``n`` of them are free, or the platform has no affinity calls.
    """
    if _CLAIMED:
        return tuple(sorted(os.sched_getaffinity(0)))
    if os.environ.get(PIN_ENV, "0") != "1":
        return None
    try:
        allowed = sorted(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return None
    if n < 1 or n >= len(allowed):
        return None
    held = _lock_cores(allowed, n)
    if held is None:
        return None
    cores = set(held)
    if not _pin_threads(cores):
        for f in held.values():
            f.close()
        return None
    _CLAIMED.extend(held.values())
    return tuple(sorted(cores))


def _lock_cores(allowed: list[int], n: int) -> dict | None:
    """``{core: open lock file}`` of the first ``n`` of ``allowed`` no other process holds,
    or ``None`` (none taken) when fewer are free."""
    try:
        import fcntl
    except ImportError:
        return None
    lock_dir = _core_lock_dir()
    held: dict = {}
    for core in allowed:
        f = open(lock_dir / f"core{core}", "a")  # noqa: SIM115 - held for the process's life
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            f.close()
            continue
        held[core] = f
        if len(held) == n:
            return held
    for f in held.values():
        f.close()
    return None


def _pin_threads(cores: set[int]) -> bool:
    """Every thread of this process (those running: Ray's, XLA's) and those it will start
    on ``cores``; whether that worked."""
    import contextlib

    try:
        for tid in os.listdir("/proc/self/task"):
            with contextlib.suppress(OSError):  # a thread that has just ended
                os.sched_setaffinity(int(tid), cores)
        os.sched_setaffinity(0, cores)
    except OSError:
        return False
    return True
