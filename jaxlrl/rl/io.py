"""Saving and restoring learners through :mod:`jaxlrl.checkpoint` (the only orbax user).

Two kinds of checkpoint:

* a **run** checkpoint: the whole :class:`~jaxlrl.rl.BatchState` (Q-tables, traces,
  positions, curves, greedy paths and the history of their returns), step = episodes
  completed; metadata holds the learner config, task specs, starts, key data and a digest
  of the task arrays, so a restore refuses a checkpoint of a different run.
  :func:`run_checkpointer` makes the ``on_block`` hook of :func:`~jaxlrl.rl.run_batch`
  that writes them; :func:`restore_run_state` makes its ``initial``::

      initial = restore_run_state(ck, cfg, mdp, tasks, starts, seeds) if resume else None
      save = run_checkpointer(ck, cfg, tasks, starts, seeds, specs, every=chunk)
      result = run_batch(mdp, tasks, starts, seeds, cfg, initial=initial, on_block=save)

* a **policy** (:func:`save_policy` / :func:`load_policy`): a finished
  :class:`~jaxlrl.rl.BatchResult` with its config and task specs.
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Callable, Sequence
from typing import Any

import jax
import numpy as np

from jaxlrl import checkpoint
from jaxlrl.errors import JaxlrlError
from jaxlrl.rl.batch import batch_layout, make_run
from jaxlrl.rl.learners import LearnerConfig, make_keys
from jaxlrl.rl.tasks import Task
from jaxlrl.rl.types import BatchResult, BatchState, BlockEvent, GridMDP, TaskArrays

__all__ = [
    "load_policy",
    "restore_run_state",
    "run_checkpointer",
    "run_meta",
    "save_policy",
    "save_run",
]

RUN_KIND = "jaxlrl.rl.run"
POLICY_KIND = "jaxlrl.rl.policy"
#: Metadata fields that must match for a run checkpoint to be resumed.
RUN_FIELDS = ("config", "num_tasks", "num_seeds", "starts", "key_data", "tasks_digest")


def _digest(tasks: TaskArrays) -> str:
    h = hashlib.sha256()
    for name in TaskArrays._fields:
        arr = np.ascontiguousarray(np.asarray(getattr(tasks, name)))
        h.update(name.encode())
        h.update(str(arr.dtype).encode() + str(arr.shape).encode())
        h.update(arr.tobytes())
    return h.hexdigest()


def run_meta(
    cfg: LearnerConfig,
    tasks: TaskArrays,
    starts: Any,
    keys: Any,
    specs: Sequence[Task] | None = None,
) -> dict:
    """JSON metadata identifying a run (config, tasks ``[T, S]``, starts ``[T]``, keys ``[K]``;
    integer seeds are turned into keys)."""
    key_data = np.asarray(jax.random.key_data(make_keys(keys))).astype(np.int64)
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
    """Saves the run state (its first ``B = T*K`` learners; padding is dropped)."""
    B = meta["num_tasks"] * meta["num_seeds"]
    host = jax.tree_util.tree_map(lambda x: np.asarray(x)[:B], jax.device_get(state))
    done = int(episodes_done)
    checkpoint.save(directory, done, host, dict(meta, episodes_done=done))


def run_checkpointer(
    directory: str | os.PathLike,
    cfg: LearnerConfig,
    tasks: TaskArrays,
    starts: Any,
    seeds: Any,
    specs: Sequence[Task] | None = None,
    *,
    every: int | None = None,
) -> Callable[[BlockEvent], None]:
    """An ``on_block`` hook for :func:`~jaxlrl.rl.run_batch` that saves run checkpoints.

    Args:
      directory: checkpoint folder (one per run).
      cfg, tasks, starts, seeds: those of the run (stored in the metadata).
      specs: the :class:`Task` objects (stored in the metadata).
      every: save every this many episodes (a multiple of ``cfg.eval_every``) and at the
        end; ``None``: at the end only.

    Returns:
      ``on_block(event)``.

    Raises:
      JaxlrlError: ``every`` is not a positive multiple of ``cfg.eval_every``.
    """
    every = cfg.episodes if every is None else every
    if isinstance(every, bool) or int(every) < 1 or int(every) % cfg.eval_every:
        raise JaxlrlError(
            f"chunk_episodes must be a positive multiple of eval_every ({cfg.eval_every}), "
            f"got {every!r}",
            field="chunk_episodes",
        )
    every = int(every)
    meta = run_meta(cfg, tasks, starts, seeds, specs)

    def on_block(event: BlockEvent) -> None:
        end = event.episodes_done
        if end % every == 0 or end == event.episodes_total or event.final:
            save_run(directory, event.state, meta, end)

    return on_block


def _check_meta(directory, saved: dict, meta: dict) -> None:
    if saved.get("kind") != RUN_KIND:
        raise JaxlrlError(f"not a run checkpoint (kind {saved.get('kind')!r})", file=directory)
    for field in RUN_FIELDS:
        if saved.get(field) != meta[field]:
            raise JaxlrlError(
                f"checkpoint was written by a different run: '{field}' differs (saved "
                f"{str(saved.get(field))[:200]}, now {str(meta[field])[:200]}); use another "
                "directory or resume=False",
                file=directory,
                field=field,
            )


def restore_run_state(
    directory: str | os.PathLike,
    cfg: LearnerConfig,
    mdp: GridMDP,
    tasks: TaskArrays,
    starts: Any,
    seeds: Any,
) -> tuple[BatchState, int] | None:
    """The newest run state in ``directory``, as ``run_batch(..., initial=)`` takes it.

    Args:
      directory: checkpoint folder written by :func:`run_checkpointer`.
      cfg, mdp, tasks, starts, seeds: those of the run to continue (``tasks [T, S]``,
        ``starts [T]``, ``seeds [K]``).

    Returns:
      ``(state, episodes_done)`` with a :class:`BatchState` of ``B = T * K`` learners
      (numpy), or ``None`` when ``directory`` holds no checkpoint.

    Raises:
      JaxlrlError: the checkpoint belongs to another run (names the differing field).
    """
    if checkpoint.latest_step(directory) is None:
        return None
    keys = make_keys(seeds)
    starts = np.asarray(starts)
    tidx, sidx, _ = batch_layout(int(starts.shape[0]), int(keys.shape[0]))
    meta = run_meta(cfg, tasks, starts, keys)
    fns = make_run(cfg, *np.shape(mdp.next_state))
    template = jax.eval_shape(fns.init, keys[sidx], np.asarray(starts[tidx], np.int32))
    state, saved, step = checkpoint.restore(directory, template)
    _check_meta(directory, saved, meta)
    return state, int(saved.get("episodes_done", step))


def save_policy(
    directory: str | os.PathLike,
    result: BatchResult,
    cfg: LearnerConfig,
    specs: Sequence[Task] | None = None,
    extra: dict | None = None,
    *,
    step: int = 0,
) -> None:
    """Saves a :class:`~jaxlrl.rl.BatchResult` with its config and task specs."""
    meta = {
        "kind": POLICY_KIND,
        "config": cfg.to_dict(),
        "specs": [t.to_dict() for t in specs] if specs is not None else None,
        "extra": dict(extra or {}),
    }
    state = {k: np.asarray(v) for k, v in result._asdict().items()}
    checkpoint.save(directory, step, state, meta)


def load_policy(
    directory: str | os.PathLike, *, step: int | None = None
) -> tuple[BatchResult, LearnerConfig, dict]:
    """Loads what :func:`save_policy` wrote.

    Returns:
      ``(result: BatchResult, cfg: LearnerConfig, meta: dict)``.
    """
    state, meta, _ = checkpoint.restore(directory, None, step=step)
    if meta.get("kind") != POLICY_KIND:
        raise JaxlrlError(f"not a policy checkpoint (kind {meta.get('kind')!r})", file=directory)
    missing = [f for f in BatchResult._fields if f not in state]
    if missing:
        raise JaxlrlError(f"policy checkpoint lacks {missing}", file=directory)
    result = BatchResult(**{f: np.asarray(state[f]) for f in BatchResult._fields})
    return result, LearnerConfig.from_dict(meta["config"], file=directory), meta
