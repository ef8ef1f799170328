"""Saving and restoring learners through :mod:`jaxlrl.checkpoint` (the only orbax user).

Two kinds of checkpoint:

* a **run** checkpoint (written by ``run_batch(..., checkpoint_dir=...)``): the whole
  :class:`~jaxlrl.rl.batch.BatchState` (Q-tables, traces, positions, curves, greedy paths)
  plus the stacked task arrays, step = episodes completed; metadata holds the learner
  config, task specs, starts and key data, so ``resume=True`` refuses a checkpoint of a
  different run;
* a **policy** (:func:`save_policy` / :func:`load_policy`): a finished
  :class:`~jaxlrl.rl.batch.BatchResult` with its config and task specs.
"""
from __future__ import annotations

import hashlib
import os
from typing import Any, Sequence

import jax
import numpy as np

from jaxlrl import checkpoint
from jaxlrl.errors import JaxlrlError
from jaxlrl.rl.learners import LearnerConfig
from jaxlrl.rl.tasks import Task, TaskArrays

__all__ = ["run_meta", "save_run", "restore_run", "save_policy", "load_policy"]

RUN_KIND = "jaxlrl.rl.run"
POLICY_KIND = "jaxlrl.rl.policy"


def _digest(tasks: TaskArrays) -> str:
    h = hashlib.sha256()
    for name in TaskArrays._fields:
        arr = np.ascontiguousarray(np.asarray(getattr(tasks, name)))
        h.update(name.encode())
        h.update(str(arr.dtype).encode() + str(arr.shape).encode())
        h.update(arr.tobytes())
    return h.hexdigest()


def run_meta(cfg: LearnerConfig, tasks: TaskArrays, starts, keys,
             specs: Sequence[Task] | None = None) -> dict:
    """JSON metadata identifying a run (config, tasks, starts, keys)."""
    key_data = np.asarray(jax.random.key_data(keys)).astype(np.int64)
    T = int(np.shape(tasks.reward)[0])
    return {
        "kind": RUN_KIND,
        "config": cfg.to_dict(),
        "num_tasks": T,
        "num_seeds": int(key_data.shape[0]),
        "starts": [int(s) for s in np.asarray(starts)],
        "key_data": key_data.tolist(),
        "tasks_digest": _digest(tasks),
        "specs": [t.to_dict() for t in specs] if specs is not None else None,
    }


def save_run(directory: str | os.PathLike, state: Any, meta: dict, episodes_done: int) -> None:
    """Saves the run state (first ``B = T*K`` learners; padding is dropped)."""
    B = meta["num_tasks"] * meta["num_seeds"]
    host = jax.tree_util.tree_map(lambda x: np.asarray(x)[:B], jax.device_get(state))
    checkpoint.save(directory, int(episodes_done), host, dict(meta, episodes_done=int(episodes_done)))


def restore_run(directory: str | os.PathLike, template: Any, meta: dict) -> tuple[Any, int] | None:
    """Newest run state in ``directory`` matching ``meta``; ``None`` when there is none.

    The state comes back padded like ``template`` (padding repeats learner 0, as in
    ``run_batch``).

    Raises:
      JaxlrlError: the checkpoint belongs to another run (names the differing field).
    """
    if checkpoint.latest_step(directory) is None:
        return None
    B = meta["num_tasks"] * meta["num_seeds"]
    host_template = jax.tree_util.tree_map(
        lambda x: jax.ShapeDtypeStruct((B,) + tuple(np.shape(x))[1:], np.asarray(x).dtype)
        if hasattr(x, "shape") else x, jax.device_get(template))
    state, saved, step = checkpoint.restore(directory, host_template)
    if saved.get("kind") != RUN_KIND:
        raise JaxlrlError(f"not a run checkpoint (kind {saved.get('kind')!r})", file=directory)
    for field in ("config", "num_tasks", "num_seeds", "starts", "key_data", "tasks_digest"):
        if saved.get(field) != meta[field]:
            raise JaxlrlError(f"checkpoint was written by a different run: '{field}' differs "
                              f"(saved {str(saved.get(field))[:200]}, now "
                              f"{str(meta[field])[:200]}); use another directory or "
                              "resume=False", file=directory, field=field)
    Bp = int(np.shape(jax.tree_util.tree_leaves(template)[0])[0])
    pad = np.concatenate([np.arange(B), np.zeros(Bp - B, np.int64)])
    state = jax.tree_util.tree_map(lambda x: np.asarray(x)[pad], state)
    return state, int(saved.get("episodes_done", step))


def save_policy(directory: str | os.PathLike, result: Any, cfg: LearnerConfig,
                specs: Sequence[Task] | None = None, extra: dict | None = None,
                *, step: int = 0) -> None:
    """Saves a :class:`~jaxlrl.rl.batch.BatchResult` with its config and task specs."""
    meta = {"kind": POLICY_KIND, "config": cfg.to_dict(),
            "specs": [t.to_dict() for t in specs] if specs is not None else None,
            "extra": dict(extra or {})}
    checkpoint.save(directory, step, {k: np.asarray(v) for k, v in result._asdict().items()},
                    meta)


def load_policy(directory: str | os.PathLike, *, step: int | None = None):
    """Loads what :func:`save_policy` wrote.

    Returns:
      ``(result: BatchResult, cfg: LearnerConfig, meta: dict)``.
    """
    from jaxlrl.rl.batch import BatchResult

    state, meta, _ = checkpoint.restore(directory, None, step=step)
    if meta.get("kind") != POLICY_KIND:
        raise JaxlrlError(f"not a policy checkpoint (kind {meta.get('kind')!r})", file=directory)
    missing = [f for f in BatchResult._fields if f not in state]
    if missing:
        raise JaxlrlError(f"policy checkpoint lacks {missing}", file=directory)
    result = BatchResult(**{f: np.asarray(state[f]) for f in BatchResult._fields})
    return result, LearnerConfig(**meta["config"]), meta
