"""Restoring a finished run from its folder (``jaxlrl render``): the model it names, the grid
and per-task arrays recomputed from the saved config, the Q-tables from the policy
checkpoint, which must have been trained under that same config."""

from __future__ import annotations

import os
from pathlib import Path
from typing import NamedTuple

import numpy as np

from jaxlrl import latent, rl
from jaxlrl.errors import JaxlrlError
from jaxlrl.motion import Dataset
from jaxlrl.pipeline.fitting import load_model_and_dataset
from jaxlrl.pipeline.metrics import data_kinematics
from jaxlrl.pipeline.plan import PlanResult, plan_result, prepare_tasks
from jaxlrl.pipeline.policy import load_policy, policy_config_fields
from jaxlrl.pipeline.rundir import RunDir, differing_fields
from jaxlrl.pipeline.space import LatentGrid, build_grid

__all__ = ["LoadedRun", "load_run"]


class LoadedRun(NamedTuple):
    """A run restored from its folder (:func:`load_run`)."""

    result: PlanResult
    dataset: Dataset
    model: latent.LatentModel
    grid: LatentGrid


def _check_policy(batch: rl.BatchResult, learners: int, mdp: rl.GridMDP, file: Path) -> None:
    """The policy's arrays against the run: ``q [B, S, A]`` with ``B`` = tasks × seeds and
    the grid's ``S``, ``A``; paths of grid states (or -1 padding) no longer than stored."""
    s, a = (int(n) for n in np.shape(mdp.next_state))
    q_shape = tuple(int(n) for n in np.shape(batch.q))
    if q_shape != (learners, s, a):
        raise JaxlrlError(
            f"policy checkpoint's Q-tables have shape {list(q_shape)}, expected "
            f"[{learners}, {s}, {a}] (the run's tasks × seeds, grid states, actions)",
            file=file,
        )
    path, plen = np.asarray(batch.path), np.asarray(batch.path_len)
    if (
        path.ndim != 2
        or path.shape[0] != learners
        or np.shape(plen) != (learners,)
        or np.any(path >= s)
        or np.any(path < -2)
        or np.any(plen < 1)
        or np.any(plen > path.shape[1])
    ):
        raise JaxlrlError(
            "policy checkpoint's greedy paths do not fit the run's grid (damaged)", file=file
        )
    if not np.all(np.isfinite(np.asarray(batch.q))):
        raise JaxlrlError("policy checkpoint holds non-finite Q-values (damaged)", file=file)


def _check_trained_under(run_dir: RunDir) -> None:
    """The policy's recorded config field hashes against ``config.json``'s.

    Raises:
      JaxlrlError: they differ (the fields named): the Q-tables were trained on another
        configuration (a swapped ``policy/`` or an edited ``config.json``).
    """
    trained = policy_config_fields(run_dir)
    if trained is None:
        return  # a policy written before it recorded its config
    fields = differing_fields(trained, run_dir.config_fields())
    if fields:
        raise JaxlrlError(
            f"the policy was trained under another configuration ({', '.join(fields)}); "
            "config.json does not describe it",
            file=run_dir.policy_dir,
            field=fields[0],
        )


def load_run(path: str | os.PathLike) -> LoadedRun:
    """Restores a run written by ``jaxlrl demo`` / ``jaxlrl plan``.

    The grid and the per-task arrays are recomputed from the model and the saved config
    (deterministic); Q-tables, curves and paths come from the policy checkpoint.

    Raises:
      JaxlrlError: not a run folder, an unreadable or edited config (the fields named), a
        damaged checkpoint, or a policy trained under another config or that does not match
        the run's tasks × seeds.
    """
    run_dir = RunDir.open(path)
    cfg, task_file, model_ref = run_dir.read_config()
    _check_trained_under(run_dir)
    model, dataset, _ = load_model_and_dataset(model_ref or run_dir.path)
    grid = build_grid(model, dataset, cfg)
    batch = load_policy(run_dir)
    prep = prepare_tasks(model, dataset, grid, task_file, cfg, kinematics=data_kinematics(dataset))
    _check_policy(batch, len(task_file.tasks) * prep.seeds, prep.mdp, run_dir.policy_dir)
    return LoadedRun(plan_result(prep, batch, task_file, dataset, grid), dataset, model, grid)
