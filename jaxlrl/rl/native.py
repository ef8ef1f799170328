"""The native CPU kernel of the batched SARSA(λ) learner: built, loaded and registered on the host.

``sarsa_ffi.cc`` (beside this file) holds an XLA FFI handler that runs a block of learners
with sparse traces to the end of an evaluation block, in place on XLA's buffers, with the
arithmetic of the pure-JAX step (:func:`jaxlrl.rl.learner_step`) in the same order, so the
two are bit-identical (tested). :func:`load` builds it with
:func:`jaxlrl.nativebuild.build_library`, as the GP kernel is: it compiles the source once
per machine with ``$CXX`` (default ``c++``) against the FFI headers that ship with jaxlib,
caches the library under ``$JAXLRL_CACHE_DIR`` (default ``$XDG_CACHE_HOME/jaxlrl`` or
``~/.cache/jaxlrl``), keyed by a hash of the source, the compiler command and the jaxlib
version, and registers the handlers. It runs on the host, outside any trace (the route is
resolved by :func:`jaxlrl.rl.resolve_kernel` before jit); its result is cached for the
process. When the build is impossible (no compiler, no headers, ``JAXLRL_NATIVE=0``) it
returns ``None`` and the route ``"auto"`` resolves to the pure-JAX step; the reason is in
:func:`status`.
"""

from __future__ import annotations

import functools
import os
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import jaxlib
import numpy as np

from jaxlrl.nativebuild import DISABLE_ENV, NativeUnavailable, load_library
from jaxlrl.rl.learners import epsilon_at

__all__ = [
    "DISABLE_ENV",
    "GREEDY_TARGETS",
    "TARGETS",
    "greedy",
    "load",
    "sarsa_block",
    "status",
    "xla_fuses_multiply_add",
]


@functools.cache
def xla_fuses_multiply_add() -> bool:
    """Whether XLA's CPU compiler here fuses ``a + b * c`` into one multiply-add (it does
    where the CPU has FMA instructions): the greedy return of
    :func:`jaxlrl.rl.batch.greedy_step_path` (``ret + disc * r``) rounds accordingly, and
    :func:`greedy` follows. Probed once with values whose fused and unfused results differ;
    call on the host."""
    b = np.float32(1 + 2**-12)
    out = jax.jit(lambda a, b, c: a + b * c)(np.float32(-1), b, b)
    return bool(np.asarray(out) != np.float32(2**-11))


SOURCE = Path(__file__).with_name("sarsa_ffi.cc")
TARGETS = {"float32": "jaxlrl_sarsa_block_f32", "float64": "jaxlrl_sarsa_block_f64"}
GREEDY_TARGETS = {"float32": "jaxlrl_greedy_f32", "float64": "jaxlrl_greedy_f64"}


def _command(include_dir: str, out: Path) -> list[str]:
    cxx = os.environ.get("CXX", "c++")
    flags = ["-O3", "-std=c++17", "-shared", "-fPIC", "-pthread", "-ffp-contract=off", "-w"]
    return [cxx, *flags, "-I", include_dir, str(SOURCE), "-o", str(out)]


@functools.cache
def load_result() -> tuple[Path | None, str]:
    try:
        path, _ = load_library(
            SOURCE,
            _command,
            (jaxlib.__version__.encode(), sys.platform.encode()),
            (*TARGETS.values(), *GREEDY_TARGETS.values()),
        )
        xla_fuses_multiply_add()  # probed here, on the host, before any trace needs it
        return path, ""
    except NativeUnavailable as e:
        return None, str(e)


def load() -> Path | None:
    """The loaded library's path (built on the first call in this process), or ``None`` when
    it cannot be had (the reason: :func:`status`). Call on the host, outside any trace."""
    return load_result()[0]


def status() -> str:
    """``"loaded from PATH"``, ``"not built: REASON"``, or ``"not tried"``."""
    if load_result.cache_info().currsize == 0:
        return "not tried"
    path, why = load_result()
    return f"loaded from {path}" if path is not None else f"not built: {why}"


#: The learner fields after ``q`` and the trace, in the kernel's argument order.
_SCALARS = ("s", "a", "t", "ep", "ret", "steps", "returns")


def sarsa_block(cfg, learner, keys, tidx, starts, env, ep_end, *, threads: int):
    """Runs every learner of the batch to ``ep_end`` episodes with the native kernel.

    Args:
      cfg: a :class:`jaxlrl.rl.LearnerConfig` (``algorithm="sarsa"``, ``impl="sparse"``).
      learner: the batched :class:`jaxlrl.rl.LearnerState` (leading axis ``B``).
      keys: ``[B]`` typed keys.
      tidx, starts: ``[B]`` int32 task index and start state.
      env: ``(mdp, tasks)`` as :func:`jaxlrl.rl.make_run`'s functions take them.
      ep_end: int32 scalar episode count to reach.
      threads: worker threads of the kernel (results do not depend on it).

    Returns:
      The updated learner state (bit-identical to the pure-JAX ``run_block``).
    """
    mdp, tasks = env
    tr = learner.trace
    state = (learner.q, tr.s, tr.a, tr.e, tr.ptr, *(getattr(learner, f) for f in _SCALARS))
    E = cfg.episodes
    eps = jnp.broadcast_to(
        jnp.asarray(epsilon_at(cfg, jnp.arange(E + 1, dtype=jnp.int32)), jnp.float32), (E + 1,)
    )
    words = jax.random.key_data(keys).astype(jnp.uint32).reshape(keys.shape[0], -1)[:, :2]
    args = (
        *state,
        words,
        jnp.asarray(tidx, jnp.int32),
        jnp.asarray(starts, jnp.int32),
        mdp.next_state,
        tasks.reward,
        tasks.terminal,
        tasks.blocked,
        tasks.penalty,
        eps,
        jnp.asarray(ep_end, jnp.int32),
    )
    out = jax.ffi.ffi_call(
        TARGETS[cfg.dtype],
        tuple(jax.ShapeDtypeStruct(x.shape, x.dtype) for x in state),
        vmap_method="sequential",
        input_output_aliases={i: i for i in range(len(state))},
    )(
        *args,
        alpha=np.float64(cfg.alpha),
        gamma=np.float64(cfg.gamma),
        gl=np.float64(cfg.gamma * cfg.lam),
        max_steps=np.int32(cfg.max_steps),
        replacing=cfg.trace == "replacing",
        threefry=cfg.rng == "threefry",
        threads=np.int64(threads),
    )
    q, ts, ta, te, ptr, *rest = out
    trace = tr._replace(s=ts, a=ta, e=te, ptr=ptr)
    return learner._replace(q=q, trace=trace, **dict(zip(_SCALARS, rest)))


def greedy(q, tidx, starts, env, path_len: int, gamma: float):
    """Greedy paths ``[B, L]`` int32 and their discounted returns ``[B]`` for every learner,
    as :func:`jaxlrl.rl.batch.greedy_step_path` computes them (bit-identical, tested)."""
    mdp, tasks = env
    B = q.shape[0]
    out = jax.ffi.ffi_call(
        GREEDY_TARGETS[str(q.dtype)],
        (jax.ShapeDtypeStruct((B, path_len), jnp.int32), jax.ShapeDtypeStruct((B,), q.dtype)),
        vmap_method="sequential",
    )(
        q,
        jnp.asarray(tidx, jnp.int32),
        jnp.asarray(starts, jnp.int32),
        mdp.next_state,
        tasks.reward,
        tasks.terminal,
        tasks.blocked,
        tasks.penalty,
        gamma=np.float64(gamma),
        fma=xla_fuses_multiply_add(),
    )
    return out[0], out[1]
