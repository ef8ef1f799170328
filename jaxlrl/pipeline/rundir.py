"""The one owner of a run folder.

A :class:`RunDir` creates the folder (never silently over an existing one), writes
``config.json`` and checks it on ``--resume``, knows where the checkpoints live (``model/``,
``fit_state/``, ``policies/``, ``policy/``), writes the AMC/BVH exports and writes
``summary.json`` once. Commands and experiments go through it; :func:`load_run` restores a
finished run from its folder.

Layout::

    config.json      {"config": PlanConfig, "tasks": TaskFile, "model": model folder (plan)}
    model/           latent-model checkpoint          fit_state/   fit checkpoints (resume)
    policies/        learner checkpoints (resume)     policy/      final Q-tables, curves
    compare/         Figure 2/3 comparison fits       figures/ animations/ exports/
    summary.json     report.html (written with summary.json)
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import time
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from jaxlrl import checkpoint, latent, motion, rl
from jaxlrl.errors import JaxlrlError
from jaxlrl.motion import Dataset
from jaxlrl.paths import default_runs_dir
from jaxlrl.pipeline.config import PlanConfig
from jaxlrl.pipeline.coords import DATA_READING
from jaxlrl.pipeline.fitting import load_model_and_dataset
from jaxlrl.pipeline.plan import PlanResult, plan_result, prepare_tasks
from jaxlrl.pipeline.space import LatentGrid, build_grid
from jaxlrl.pipeline.taskfile import TaskFile, parse_task_dict

__all__ = ["CONFIG_FILE", "SUMMARY_FILE", "LoadedRun", "RunDir", "load_run"]

CONFIG_FILE = "config.json"
SUMMARY_FILE = "summary.json"


def _default_path(default_name: str) -> Path:
    stamp = time.strftime("%Y%m%d-%H%M%S")
    path = default_runs_dir() / f"{default_name}-{stamp}"
    k = 1
    while path.exists():
        path = default_runs_dir() / f"{default_name}-{stamp}-{k}"
        k += 1
    return path


class RunDir:
    """A run folder (see the module docstring for its layout).

    Args:
      path: the folder (made absolute).
      resume: this session continues an interrupted run in ``path``.
    """

    def __init__(self, path: str | os.PathLike, *, resume: bool = False, kind: str = "run"):
        self.path = Path(path).expanduser().resolve()
        self.resume = bool(resume)
        self.kind = kind
        self._summary_written = False

    # ---- creating and opening

    @classmethod
    def create(
        cls,
        out: str | os.PathLike | None,
        *,
        default_name: str,
        resume: bool = False,
        overwrite: bool = False,
        marker: str = CONFIG_FILE,
        resume_empty: bool = False,
    ) -> RunDir:
        """Resolves and creates the run folder; never silently overwrites one that exists.

        Args:
          out: ``--out`` (``None``: ``checkpoints/<default_name>-<timestamp>``).
          default_name: run name prefix for the default folder.
          resume: continue the run in ``out`` (which must hold ``marker``).
          overwrite: delete an existing ``out`` first.
          marker: file or folder written at the start of every run (``config.json``).
          resume_empty: ``--resume`` also accepts an existing empty folder (a run killed
            before it wrote ``marker``; it starts afresh).

        Raises:
          JaxlrlError: ``out`` is a file, is not empty (without ``--resume`` or
            ``--overwrite``), or holds nothing to resume.
        """
        if out is None:
            if resume:
                raise JaxlrlError("--resume needs the run folder: pass --out DIR", field="--resume")
            path = _default_path(default_name)
        else:
            path = Path(out).expanduser().resolve()
        if path.exists() and not path.is_dir():
            raise JaxlrlError("--out exists and is not a folder", file=path, field="--out")
        nonempty = path.is_dir() and any(path.iterdir())
        if resume:
            if not ((path / marker).exists() or (resume_empty and path.is_dir() and not nonempty)):
                raise JaxlrlError(
                    f"nothing to resume: {marker} not found in the run folder",
                    file=path,
                    field="--resume",
                )
        elif nonempty:
            if not overwrite:
                raise JaxlrlError(
                    "run folder exists and is not empty; pass --resume to "
                    "continue it or --overwrite to replace it",
                    file=path,
                    field="--out",
                )
            shutil.rmtree(path)
        path.mkdir(parents=True, exist_ok=True)
        return cls(path, resume=resume, kind=default_name)

    @classmethod
    def open(cls, path: str | os.PathLike) -> RunDir:
        """An existing run folder (to read; it must hold ``config.json``)."""
        run = cls(path)
        if not run.config_path.is_file():
            raise JaxlrlError(f"not a run folder: {CONFIG_FILE} is missing", file=run.path)
        return run

    # ---- locations

    @property
    def config_path(self) -> Path:
        return self.path / CONFIG_FILE

    @property
    def summary_path(self) -> Path:
        return self.path / SUMMARY_FILE

    @property
    def model_dir(self) -> Path:
        """Latent-model checkpoint."""
        return self.path / "model"

    @property
    def fit_state_dir(self) -> Path:
        """Fit checkpoints (``--resume`` of a fit)."""
        return self.path / "fit_state"

    @property
    def policies_dir(self) -> Path:
        """Learner checkpoints written during the run (``--resume`` of a plan)."""
        return self.path / "policies"

    @property
    def policy_dir(self) -> Path:
        """The final policy (Q-tables, curves, paths)."""
        return self.path / "policy"

    @property
    def figures_dir(self) -> Path:
        return self.path / "figures"

    @property
    def animations_dir(self) -> Path:
        return self.path / "animations"

    @property
    def exports_dir(self) -> Path:
        return self.path / "exports"

    def relative(self, paths: list[str]) -> list[str]:
        """``paths`` relative to the run folder."""
        return [str(Path(p).relative_to(self.path)) for p in paths]

    # ---- config.json

    def write_config(
        self, cfg: PlanConfig, task_file: TaskFile, *, model: str | os.PathLike | None = None
    ) -> None:
        """Writes ``config.json``; on resume checks it against the interrupted run instead.

        Raises:
          JaxlrlError: on resume, the config or the tasks differ from the saved ones.
        """
        if self.resume:
            saved_cfg, saved_tasks, _ = self.read_config()
            if saved_cfg != cfg or saved_tasks.to_dict() != task_file.to_dict():
                raise JaxlrlError(
                    "config or tasks differ from the interrupted run; resume "
                    "with the same arguments",
                    file=self.config_path,
                )
            return
        content: dict[str, Any] = {"config": cfg.to_dict(), "tasks": task_file.to_dict()}
        if model is not None:
            content["model"] = str(model)
        self.config_path.write_text(json.dumps(content, indent=2))

    def read_config(self) -> tuple[PlanConfig, TaskFile, Path | None]:
        """``(config, tasks, model folder or None)`` from ``config.json`` (also older files
        whose learner/reward are dicts of overrides, and whose boxes, written before task files
        had ``frame``/``units``, are in the data's own frame)."""
        try:
            saved = json.loads(self.config_path.read_text())
            cfg = PlanConfig.from_dict(saved["config"])
            tasks = {**DATA_READING.to_dict(), **saved["tasks"], "offset": [0.0, 0.0, 0.0]}
            task_file = parse_task_dict(tasks, file=str(self.config_path))
            offset = saved["tasks"].get("offset", (0.0, 0.0, 0.0))
            task_file = dataclasses.replace(task_file, offset=tuple(float(v) for v in offset))
        except (json.JSONDecodeError, KeyError, TypeError) as err:
            raise JaxlrlError(f"unreadable run config: {err}", file=self.config_path) from None
        model = saved.get("model")
        return cfg, task_file, Path(model) if model else None

    # ---- checkpoints

    def save_model(
        self,
        model: latent.LatentModel,
        fit_cfg: latent.FitConfig,
        dataset: Dataset,
        extra: dict | None = None,
    ) -> None:
        """Writes the latent model (with its dataset description) to ``model/``."""
        if self.model_dir.exists():  # a resumed fit is finalised again
            shutil.rmtree(self.model_dir)
        latent.save_model(
            self.model_dir, model, config=fit_cfg, dataset_meta=dataset.meta_dict(), extra=extra
        )

    def has_model(self) -> bool:
        """Whether ``model/`` holds a finished latent-model checkpoint."""
        return checkpoint.latest_step(self.model_dir) is not None

    def save_policy(self, result: PlanResult) -> None:
        """Writes the learners' final state (and the tasks and start states) to ``policy/``."""
        rl.save_policy(
            self.policy_dir,
            result.batch,
            result.learner_config,
            list(result.tasks),
            extra={
                "task_file": result.task_file.to_dict(),
                "start_states": [int(s) for s in result.start_states],
            },
        )

    def load_policy(self) -> rl.BatchResult:
        """The final learner state from ``policy/``."""
        batch, _, _ = rl.load_policy(self.policy_dir)
        return batch

    # ---- outputs

    def export_punches(self, dataset: Dataset, result: PlanResult, punches) -> list[str]:
        """Each task's best punch as AMC and BVH in ``exports/``: the frames of ``punches``
        (one :class:`~jaxlrl.pipeline.punch.PunchFrames` per task, resampled to the capture's
        speed), the BVH at their frame rate; returns the paths."""
        self.exports_dir.mkdir(parents=True, exist_ok=True)
        written = []
        for task, frames in zip(result.tasks, punches):
            amc = self.exports_dir / f"punch_{task.name}.amc"
            bvh = self.exports_dir / f"punch_{task.name}.bvh"
            motion.save_amc(amc, dataset.skeleton, frames.poses)
            motion.save_bvh(bvh, dataset.skeleton, frames.poses, fps=frames.fps)
            written += [str(amc), str(bvh)]
        return written

    def write_summary(self, summary: dict) -> Path:
        """Writes ``summary.json`` (once per session) and ``report.html`` from it and the
        folder's figures (:func:`jaxlrl.pipeline.report.write_report`).

        Raises:
          JaxlrlError: it was already written by this :class:`RunDir`.
        """
        if self._summary_written:
            raise JaxlrlError("summary.json was already written", file=self.summary_path)
        self.summary_path.write_text(json.dumps(summary, indent=2))
        self._summary_written = True
        from jaxlrl.pipeline.report import write_report

        write_report(self.path, summary, kind=self.kind)
        return self.summary_path

    def write_json(self, name: str, content: dict) -> Path:
        """Writes another JSON file of the run (``fit.json``)."""
        path = self.path / name
        path.write_text(json.dumps(content, indent=2))
        return path


class LoadedRun(NamedTuple):
    """A run restored from its folder (:func:`load_run`)."""

    result: PlanResult
    dataset: Dataset
    model: latent.LatentModel
    grid: LatentGrid


def load_run(path: str | os.PathLike) -> LoadedRun:
    """Restores a run written by ``jaxlrl demo`` / ``jaxlrl plan``.

    The grid and the per-task arrays are recomputed from the model and the saved config
    (deterministic); Q-tables, curves and paths come from the policy checkpoint.

    Raises:
      JaxlrlError: not a run folder, an unreadable config, or a policy that does not match
        the run's tasks × seeds.
    """
    run_dir = RunDir.open(path)
    cfg, task_file, model_ref = run_dir.read_config()
    model, dataset, _ = load_model_and_dataset(model_ref or run_dir.path)
    grid = build_grid(model, dataset, cfg)
    batch = run_dir.load_policy()
    prep = prepare_tasks(model, dataset, grid, task_file, cfg)
    if int(np.shape(batch.q)[0]) != len(task_file.tasks) * prep.seeds:
        raise JaxlrlError(
            "policy checkpoint does not match the run's tasks × seeds", file=run_dir.policy_dir
        )
    return LoadedRun(plan_result(prep, batch, task_file, dataset, grid), dataset, model, grid)
