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
    .lock            the owner's PID, flock-ed for the whole run (one owner per folder)
"""

from __future__ import annotations

import dataclasses
import errno
import fcntl
import json
import os
import shutil
import time
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from jaxlrl import checkpoint, latent, rl
from jaxlrl.errors import JaxlrlError
from jaxlrl.motion import Dataset
from jaxlrl.paths import default_runs_dir
from jaxlrl.pipeline.config import PlanConfig
from jaxlrl.pipeline.coords import DATA_READING
from jaxlrl.pipeline.fitting import load_model_and_dataset
from jaxlrl.pipeline.limits import check_finite_in, check_grid_shape
from jaxlrl.pipeline.plan import PlanResult, plan_result, prepare_tasks
from jaxlrl.pipeline.punch import export_punches
from jaxlrl.pipeline.space import LatentGrid, build_grid
from jaxlrl.pipeline.taskfile import TaskFile, parse_task_dict
from jaxlrl.rl import vec3
from jaxlrl.textio import read_text

__all__ = [
    "CONFIG_FILE",
    "LOCK_FILE",
    "SUMMARY_FILE",
    "LoadedRun",
    "RunDir",
    "check_out_path",
    "load_run",
]

CONFIG_FILE = "config.json"
SUMMARY_FILE = "summary.json"
#: The owner's lock (``fcntl.flock``, held for the whole run; holds the owner's PID).
LOCK_FILE = ".lock"

#: Folders this process owns: resolved path -> open lock file descriptor (a process that
#: opens its own folder again, e.g. ``--resume`` in the same session, keeps the one lock).
_HELD: dict[Path, int] = {}


def _atomic_write(path: Path, text: str) -> None:
    """Writes ``text`` to ``path`` through a temporary file and a rename (a kill mid-write
    leaves the old file or none, never half of one)."""
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    tmp.write_text(text)
    os.replace(tmp, path)


def _owner_pid(lock: Path) -> str:
    try:
        return lock.read_text().strip() or "unknown"
    except OSError:
        return "unknown"


def _lock(path: Path) -> int:
    """Takes the folder's lock (non-blocking) and writes this PID into it.

    Raises:
      JaxlrlError: another process holds it (named by its PID), or it cannot be created.
    """
    lock = path / LOCK_FILE
    if path in _HELD:
        fd = _HELD[path]
        try:
            if os.fstat(fd).st_ino == os.stat(lock, follow_symlinks=False).st_ino:
                return fd
        except OSError:
            pass
        os.close(_HELD.pop(path))  # the folder was deleted and made again: lock the new one
    try:
        fd = os.open(lock, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW, 0o644)
    except OSError as err:
        raise JaxlrlError(
            f"cannot create the run folder's lock file: {err.strerror}", file=lock, field="--out"
        ) from None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError as err:
        os.close(fd)
        if err.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
            raise JaxlrlError(
                f"run folder is in use by another jaxlrl process (PID {_owner_pid(lock)}); "
                "wait for it to finish or choose another --out",
                file=path,
                field="--out",
            ) from None
        raise JaxlrlError(f"cannot lock the run folder: {err.strerror}", file=lock) from None
    os.ftruncate(fd, 0)
    os.write(fd, f"{os.getpid()}\n".encode())
    _HELD[path] = fd
    return fd


def _entries(path: Path) -> list[Path]:
    """The folder's entries other than the lock file."""
    return [p for p in path.iterdir() if p.name != LOCK_FILE]


def _clear(path: Path) -> None:
    """Deletes everything in ``path`` but the lock; links are removed, never followed."""
    for entry in _entries(path):
        if entry.is_symlink() or not entry.is_dir():
            entry.unlink()
        else:
            shutil.rmtree(entry)


def check_out_path(out: str | os.PathLike, *, field: str = "--out") -> Path:
    """Checks that the run folder ``out`` can be created and written, before any work.

    Returns:
      The folder, absolute (a symbolic link given as ``out`` is kept, not resolved).

    Raises:
      JaxlrlError: ``out`` is a file, lies under a file, or its nearest existing ancestor
        is not a writable folder (``/proc``, a read-only or immutable folder).
    """
    path = Path(os.path.abspath(Path(out).expanduser()))
    if path.exists() and not path.is_dir():
        raise JaxlrlError(f"{field} exists and is not a folder", file=path, field=field)
    probe = path
    while not probe.exists():
        if probe.is_symlink():
            raise JaxlrlError(
                f"{field} runs through a broken symbolic link", file=probe, field=field
            )
        probe = probe.parent
    if not probe.is_dir():
        raise JaxlrlError(
            f"{field} lies under a regular file ({probe}); expected a folder path",
            file=path,
            field=field,
        )
    if not os.access(probe, os.W_OK | os.X_OK):
        raise JaxlrlError(
            f"cannot write in {probe} (permission denied); choose another {field}",
            file=path,
            field=field,
        )
    real = probe.resolve()
    if real == Path("/proc") or Path("/proc") in real.parents:
        raise JaxlrlError(f"{field} lies under /proc; choose a real folder", file=path, field=field)
    return path


def _default_path(default_name: str) -> Path:
    stamp = time.strftime("%Y%m%d-%H%M%S")
    path = default_runs_dir() / f"{default_name}-{stamp}"
    k = 1
    while path.exists():
        path = default_runs_dir() / f"{default_name}-{stamp}-{k}"
        k += 1
    return path


def _read_json_table(path: Path, what: str) -> dict:
    """A JSON object from ``path`` (a one-line error for anything else)."""
    try:
        data = json.loads(read_text(path, what))
    except json.JSONDecodeError as err:
        raise JaxlrlError(f"invalid JSON: {err.msg}", file=path, line=err.lineno) from None
    except RecursionError:
        raise JaxlrlError("JSON nested too deeply", file=path) from None
    if not isinstance(data, dict):
        raise JaxlrlError(f"expected a JSON object, got {type(data).__name__}", file=path)
    return data


#: ``config.json``'s run settings: field -> (accepted types, ``None`` allowed).
_CONFIG_TYPES: dict[str, tuple[tuple[type, ...], bool]] = {
    "data": ((str, dict), False),  # a name, or a DataSource table
    "asf": ((str,), True),
    "amc": ((list,), False),
    "data_seed": ((int,), False),
    "data_variations": ((int,), False),
    "model": ((str,), False),
    "latent_dim": ((int,), False),
    "fit_iters": ((int,), True),
    "fit_seed": ((int,), False),
    "grid_shape": ((list,), False),
    "grid_margin": ((int, float), False),
    "max_move_step": ((int, float), True),
    "seeds": ((int,), False),
    "learner": ((dict,), False),
    "reward": ((dict,), False),
    "solver": ((str,), False),
}


def _check_plan_config(d: dict, file: Path) -> None:
    """Types and ranges of the saved run settings (before any is used)."""
    for key, value in d.items():
        if key not in _CONFIG_TYPES:
            continue  # PlanConfig.from_dict names unknown keys
        types, nullable = _CONFIG_TYPES[key]
        if value is None and nullable:
            continue
        if isinstance(value, bool) or not isinstance(value, types):
            raise JaxlrlError(
                f"expected {' or '.join(t.__name__ for t in types)}, got {value!r:.80}",
                file=file,
                field=f"config.{key}",
            )
    for key in ("data_variations", "latent_dim", "seeds", "fit_iters"):
        if isinstance(d.get(key), int) and d[key] < 1:
            raise JaxlrlError(
                f"expected a positive integer, got {d[key]}", file=file, field=f"config.{key}"
            )
    if "amc" in d and not all(isinstance(a, str) for a in d["amc"]):
        raise JaxlrlError("expected a list of file names", file=file, field="config.amc")
    if "grid_shape" in d:
        g = d["grid_shape"]
        if len(g) != 2 or not all(isinstance(n, int) and not isinstance(n, bool) for n in g):
            raise JaxlrlError(
                f"expected two integer grid sizes, got {g!r:.80}",
                file=file,
                field="config.grid_shape",
            )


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
          JaxlrlError: ``out`` is a file, lies under a file or in a folder that cannot be
            written, is not empty (without ``--resume`` or ``--overwrite``), holds nothing
            to resume, is a symbolic link given with ``--overwrite``, or is owned by
            another running process (its PID is named; the lock, ``.lock``, is held with
            ``fcntl.flock`` until this process exits or :meth:`release`).
        """
        if out is None:
            if resume:
                raise JaxlrlError("--resume needs the run folder: pass --out DIR", field="--resume")
            given = _default_path(default_name)
        else:
            given = Path(out)
        given = check_out_path(given)
        if overwrite and given.is_symlink():
            raise JaxlrlError(
                "--out is a symbolic link; --overwrite replaces only a real folder (pass the "
                "folder itself)",
                file=given,
                field="--out",
            )
        path = given.resolve()
        if resume and not path.is_dir():
            raise JaxlrlError(
                f"nothing to resume: {marker} not found in the run folder",
                file=path,
                field="--resume",
            )
        nonempty = path.is_dir() and bool(_entries(path))
        if resume:
            if not ((path / marker).exists() or (resume_empty and not nonempty)):
                raise JaxlrlError(
                    f"nothing to resume: {marker} not found in the run folder",
                    file=path,
                    field="--resume",
                )
        elif nonempty and not overwrite:
            raise JaxlrlError(
                "run folder exists and is not empty; pass --resume to "
                "continue it or --overwrite to replace it",
                file=path,
                field="--out",
            )
        if path.is_dir():
            _lock(path)  # before deleting or continuing anything: one owner at a time
            if not resume and overwrite and _entries(path):
                _clear(path)
        try:
            path.mkdir(parents=True, exist_ok=True)
        except OSError as err:
            raise JaxlrlError(
                f"cannot create the run folder: {err.strerror}", file=path, field="--out"
            ) from None
        _lock(path)
        return cls(path, resume=resume, kind=default_name)

    @classmethod
    def release(self) -> None:
        """Gives up this process's lock on the folder (the process's exit does it too)."""
        fd = _HELD.pop(self.path, None)
        if fd is not None:
            os.close(fd)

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
        _atomic_write(self.config_path, json.dumps(content, indent=2))

    def read_config(self) -> tuple[PlanConfig, TaskFile, Path | None]:
        """``(config, tasks, model folder or None)`` from ``config.json`` (also older files
        whose learner/reward are dicts of overrides, and whose boxes, written before task files
        had ``frame``/``units``, are in the data's own frame)."""
        file = self.config_path
        saved = _read_json_table(file, "run config")
        for key, kind in (("config", dict), ("tasks", dict)):
            if not isinstance(saved.get(key), kind):
                raise JaxlrlError(
                    f"expected a table '{key}', got {saved.get(key)!r:.80}", file=file, field=key
                )
        model = saved.get("model")
        if model is not None and not (isinstance(model, str) and model):
            raise JaxlrlError(
                f"expected a folder name, got {model!r:.80}", file=file, field="model"
            )
        _check_plan_config(saved["config"], file)
        try:
            cfg = PlanConfig.from_dict(saved["config"])
            check_grid_shape(cfg.grid_shape, field="config.grid_shape")
            check_finite_in(cfg.reward.to_dict(), cfg.learner.dtype, what="config.reward")
            tasks = {**DATA_READING.to_dict(), **saved["tasks"], "offset": [0.0, 0.0, 0.0]}
            task_file = parse_task_dict(tasks, file=str(file))
            offset = vec3(saved["tasks"].get("offset", [0.0, 0.0, 0.0]), "tasks.offset", file=file)
            task_file = dataclasses.replace(task_file, offset=offset)
        except JaxlrlError as err:
            raise JaxlrlError(err.message, file=file, field=err.field) from None
        except (KeyError, TypeError, ValueError, AttributeError) as err:
            raise JaxlrlError(f"unreadable run config: {err}", file=file) from None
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
        """Each task's best punch in ``exports/`` (:func:`jaxlrl.pipeline.punch.export_punches`:
        the source's units and frame rate); returns the paths."""
        return export_punches(self.exports_dir, dataset, result.tasks, punches)

    def write_summary(self, summary: dict) -> Path:
        """Writes ``summary.json`` (once per session) and ``report.html`` from it and the
        folder's figures (:func:`jaxlrl.pipeline.report.write_report`).

        Raises:
          JaxlrlError: it was already written by this :class:`RunDir`.
        """
        if self._summary_written:
            raise JaxlrlError("summary.json was already written", file=self.summary_path)
        _atomic_write(self.summary_path, json.dumps(summary, indent=2))
        self._summary_written = True
        from jaxlrl.pipeline.report import write_report

        write_report(self.path, summary, kind=self.kind)
        return self.summary_path

    def write_json(self, name: str, content: dict) -> Path:
        """Writes another JSON file of the run (``fit.json``)."""
        path = self.path / name
        _atomic_write(path, json.dumps(content, indent=2))
        return path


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
    _check_policy(batch, len(task_file.tasks) * prep.seeds, prep.mdp, run_dir.policy_dir)
    return LoadedRun(plan_result(prep, batch, task_file, dataset, grid), dataset, model, grid)
