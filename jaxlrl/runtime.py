"""Process-level JAX/XLA settings applied by entry points (CLI, tests, experiment scripts).

XLA's multi-threaded Eigen pool on CPU can wedge (all worker threads parked on futexes,
forever) when executing vmapped while-loops with linear algebra — we hit it in vmapped GP
restarts on jaxlib 0.10.2; the same symptom and the same cure are reported upstream-adjacent
(PyAutoFit #1528/#1530: ``--xla_cpu_multi_thread_eigen=false`` removes the hang). Entry
points call :func:`configure` before the first computation; library import never does.
"""
from __future__ import annotations

import os

SAFE_XLA_FLAGS = ("--xla_cpu_multi_thread_eigen=false",)


def configure() -> None:
    """Adds :data:`SAFE_XLA_FLAGS` to ``XLA_FLAGS`` (kept if the user set them otherwise) and
    turns off asynchronous dispatch on CPU (``jax_cpu_enable_async_dispatch``; a hang of
    while-loops under CPU async dispatch is reported in jax-ml/jax#25861 — the Eigen flag
    alone did not stop our vmapped-restart hang)."""
    flags = os.environ.get("XLA_FLAGS", "")
    for flag in SAFE_XLA_FLAGS:
        name = flag.split("=")[0]
        if name not in flags:
            flags = f"{flags} {flag}".strip()
    os.environ["XLA_FLAGS"] = flags
    import jax

    jax.config.update("jax_cpu_enable_async_dispatch", False)
