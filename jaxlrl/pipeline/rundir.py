"""The one owner of a run folder.

A :class:`RunDir` creates the folder (never silently over an existing one, never emptying a
folder that is not a jaxlrl run), holds its lock, writes ``config.json`` (read back through
:meth:`PlanConfig.from_dict`, the config's one schema) and checks it on ``--resume``, knows
where the checkpoints live (``model/``, ``fit_state/``, ``policies/``, ``policy/``) and
writes ``summary.json`` once, last. Every write goes through :meth:`RunDir.entry` (the folder
is still this run's; no symbolic link is followed). What is written into the folder belongs
elsewhere: the latent model (:func:`jaxlrl.pipeline.fitting.fit_into`), the policy
(:mod:`jaxlrl.pipeline.policy`), the exports (:func:`jaxlrl.pipeline.punch.export_punches`);
:func:`jaxlrl.pipeline.restore.load_run` restores a finished run from its folder.

Layout::

    config.json      {"config": PlanConfig, "tasks": TaskFile, "model": model folder (plan)}
    model/           latent-model checkpoint          fit_state/   fit checkpoints (resume)
    policies/        learner checkpoints (resume)     policy/      final Q-tables, curves
    compare/         Figure 2/3 comparison fits       figures/ animations/ exports/
    summary.json     report.html (written just before summary.json)
    .lock            the owner's PID, flock-ed for the whole run (one owner per folder)
    .jaxlrl-run.json the run marker: the SHA-256 of config.json / summary.json / fit.json
                     and of each config field as written, and a fit's settings
"""

from __future__ import annotations

import contextlib
import dataclasses
import errno
import fcntl
import hashlib
import json
import math
import os
import shutil
import stat
import time
from pathlib import Path
from typing import Any

import numpy as np

from jaxlrl import checkpoint
from jaxlrl.errors import JaxlrlError
from jaxlrl.motion import Dataset
from jaxlrl.paths import default_runs_dir
from jaxlrl.pipeline.config import PlanConfig
from jaxlrl.pipeline.coords import DATA_READING
from jaxlrl.pipeline.limits import check_finite_in, check_grid_shape
from jaxlrl.pipeline.report import REPORT_FILE, write_report
from jaxlrl.pipeline.taskfile import TaskFile, parse_task_dict
from jaxlrl.rl import vec3
from jaxlrl.textio import read_text, write_text_atomic

__all__ = [
    "CONFIG_FILE",
    "LOCK_FILE",
    "MARKER_FILE",
    "SUMMARY_FILE",
    "RunDir",
    "check_out_path",
    "data_fingerprint",
    "discard_refused",
    "differing_fields",
    "field_hashes",
    "read_json_table",
]

CONFIG_FILE = "config.json"
SUMMARY_FILE = "summary.json"
#: The owner's lock (``fcntl.flock``, held for the whole run; holds the owner's PID).
LOCK_FILE = ".lock"
#: The run marker, written when the folder is made: the folder is jaxlrl's (``--overwrite``
#: empties only a folder holding it, or an empty one), and the SHA-256 of ``config.json`` /
#: ``summary.json`` and of each config field as written (a hand edit is named on reading).
MARKER_FILE = ".jaxlrl-run.json"
#: Entries a folder may hold and still count as empty (a run killed while being made).
_OURS_WHEN_ALONE = {LOCK_FILE, MARKER_FILE}

#: Run folders this process made (or took over empty) and has not finished: what
#: :func:`discard_refused` may remove when the run is refused.
_FRESH: list[RunDir] = []
#: What a refused fresh run may hold and still be removed (nothing of value written yet).
_REFUSED_LEFTOVERS = {LOCK_FILE, MARKER_FILE, CONFIG_FILE}

#: Folders this process owns: resolved path -> open lock file descriptor (a process that
#: opens its own folder again, e.g. ``--resume`` in the same session, keeps the one lock).
_HELD: dict[Path, int] = {}


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def field_hashes(content: dict, prefix: str = "") -> dict[str, str]:
    """SHA-256 of every field of ``content`` (nested tables flattened to ``a.b`` names):
    what :meth:`RunDir.read_config` compares to name the fields a hand edit changed."""
    out: dict[str, str] = {}
    for key, value in content.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict) and value:
            out.update(field_hashes(value, f"{name}."))
        else:
            out[name] = _sha256(json.dumps(value, sort_keys=True).encode())
    return out


def data_fingerprint(dataset: Dataset) -> str:
    """SHA-256 of a dataset's frames ``Y [N, D]`` and sequence starts (a fit's settings)."""
    digest = hashlib.sha256()
    for a in (dataset.Y, dataset.seq_starts):
        a = np.ascontiguousarray(a)
        digest.update(f"{a.dtype}{a.shape}".encode() + a.tobytes())
    return digest.hexdigest()


def differing_fields(saved: dict[str, str], now: dict[str, str]) -> list[str]:
    """Names of the fields whose hashes differ, or that one side lacks."""
    return sorted(k for k in set(saved) | set(now) if saved.get(k) != now.get(k))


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


def _is_ours(path: Path) -> bool:
    """Whether ``path`` holds the run marker (a regular file), or nothing but ours."""
    marker = path / MARKER_FILE
    if marker.is_file() and not marker.is_symlink():
        return True
    return {p.name for p in path.iterdir()} <= _OURS_WHEN_ALONE


def _not_empty(resumable: bool) -> str:
    """The refusal of a non-empty ``--out``: what the command can do about it."""
    what = (
        "pass --resume to continue it or --overwrite to replace it"
        if resumable
        else "pass --overwrite to replace it, or choose another --out"
    )
    return f"run folder exists and is not empty; {what}"


def _check_not_precious(path: Path, field: str) -> None:
    """``--overwrite`` never empties ``/``, the home folder, the working folder or any of
    its ancestors."""
    cwd = Path.cwd().resolve()
    home = Path.home().resolve()
    if path in (cwd, home, Path(path.anchor)) or path in cwd.parents:
        what = "the home folder" if path == home else "the working folder or one above it"
        raise JaxlrlError(
            f"--overwrite refuses to empty {what}; pass a run folder of its own",
            file=path,
            field=field,
        )


def _symlink_inside(path: Path) -> Path | None:
    """The first symbolic link anywhere under ``path`` (jaxlrl never writes one)."""
    for root, dirs, files in os.walk(path, followlinks=False):
        for name in (*dirs, *files):
            entry = Path(root) / name
            if entry.is_symlink():
                return entry
    return None


def check_out_path(out: str | os.PathLike, *, field: str = "--out") -> Path:
    """Checks that the run folder ``out`` can be created and written, before any work.

    Returns:
      The folder, absolute (a symbolic link given as ``out`` is kept, not resolved).

    Raises:
      JaxlrlError: ``out`` is a file, lies under a file, or its nearest existing ancestor
        is not a writable folder (``/proc``, a read-only or immutable folder).
    """
    if str(out).strip() == "":
        raise JaxlrlError(f"{field} is empty; expected a folder path", field=field)
    if len(os.fsencode(Path(out).name)) > 255 or len(os.fsencode(str(out))) > 4000:
        raise JaxlrlError(
            f"{field} is too long (a name of at most 255 bytes, a path of at most 4000)",
            field=field,
        )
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


#: The largest ``config.json`` / ``summary.json`` read back.
MAX_RUN_JSON_BYTES = 64 * 2**20


def read_json_table(path: Path, what: str) -> dict:
    """A JSON object from ``path`` (a one-line error for anything else: not a regular file,
    too large, not UTF-8, not JSON, not an object)."""
    try:
        data = json.loads(read_text(path, what, max_bytes=MAX_RUN_JSON_BYTES))
    except json.JSONDecodeError as err:
        raise JaxlrlError(f"invalid JSON: {err.msg}", file=path, line=err.lineno) from None
    except RecursionError:
        raise JaxlrlError("JSON nested too deeply", file=path) from None
    if not isinstance(data, dict):
        raise JaxlrlError(f"expected a JSON object, got {type(data).__name__}", file=path)
    return data


class RunDir:
    """A run folder (see the module docstring for its layout).

    The instance holds the folder open and, before every write (and whenever a checkpoint
    folder is asked for), checks that the path still names that folder and that the entry
    written is not a symbolic link: a folder deleted or replaced under a running process,
    or a link planted in it, stops the run with a :class:`JaxlrlError`.

    Args:
      path: the folder (made absolute).
      resume: this session continues an interrupted run in ``path``.
    """

    def __init__(self, path: str | os.PathLike, *, resume: bool = False, kind: str = "run"):
        self.path = Path(path).expanduser().resolve()
        self.resume = bool(resume)
        self.kind = kind
        self._summary_written = False
        self._config_fields: dict[str, str] | None = None
        self._made = False
        try:
            st = os.stat(self.path)
        except OSError:
            st = None
        self._identity = None if st is None else (st.st_dev, st.st_ino)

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
        settings: dict | None = None,
        resumable: bool = True,
    ) -> RunDir:
        """Resolves and creates the run folder; never silently overwrites one that exists.

        Every check that can refuse runs before anything is created or deleted.

        Args:
          out: ``--out`` (``None``: ``checkpoints/<default_name>-<timestamp>``).
          default_name: run name prefix for the default folder.
          resume: continue the run in ``out`` (which must hold ``marker``).
          overwrite: empty an existing ``out`` first (only a jaxlrl run folder, one that
            holds :data:`MARKER_FILE`, or an empty one).
          marker: file or folder written at the start of every run (``config.json``).
          resume_empty: ``--resume`` also accepts an existing empty folder (a run killed
            before it wrote ``marker``; it starts afresh).
          settings: the run's result-relevant settings (a fit's config), recorded in the
            marker; on ``resume`` they must equal the recorded ones (differing fields named).
          resumable: the command has ``--resume`` (``jaxlrl render`` has not: a refusal
            offers ``--overwrite`` or another ``--out`` only).

        Raises:
          JaxlrlError: ``out`` is empty, too long, a file, lies under a file or in a folder
            that cannot be written, is not empty (without ``--resume`` or ``--overwrite``),
            holds nothing to resume, holds a symbolic link (``--resume``), is not a jaxlrl
            run folder, the working folder, one of its ancestors or the home folder
            (``--overwrite``), is a symbolic link given with ``--overwrite``, was written
            with other ``settings``, or is owned by another running process (its PID is
            named; the lock, ``.lock``, is held with ``fcntl.flock`` until this process
            exits).
        """
        if out is None:
            if resume:
                raise JaxlrlError("--resume needs the run folder: pass --out DIR", field="--resume")
            given = _default_path(default_name)
        else:
            given = Path(out)
        given = check_out_path(out if out is not None else given)
        if overwrite and given.is_symlink():
            raise JaxlrlError(
                "--out is a symbolic link; --overwrite replaces only a real folder (pass the "
                "folder itself)",
                file=given,
                field="--out",
            )
        path = given.resolve()
        if settings is not None:
            settings = json.loads(json.dumps(settings))
        cls._check_existing(path, resume, overwrite, marker, resume_empty, settings, resumable)
        if path.is_dir():
            _lock(path)  # before deleting or continuing anything: one owner at a time
            if not resume and overwrite and _entries(path):
                _clear(path)
        existed = path.is_dir()
        if not existed:
            try:
                path.mkdir(mode=0o755, parents=True, exist_ok=True)
            except OSError as err:
                raise JaxlrlError(
                    f"cannot create the run folder: {err.strerror}", file=path, field="--out"
                ) from None
        _lock(path)
        run = cls(path, resume=resume, kind=default_name)
        if not resume:
            run._made = not existed
            _FRESH.append(run)
        if not (resume and (path / MARKER_FILE).is_file()):
            run._write_marker({"kind": default_name, "settings": settings, "files": {}})
        return run

    @staticmethod
    def _check_existing(
        path: Path,
        resume: bool,
        overwrite: bool,
        marker: str,
        resume_empty: bool,
        settings: dict | None,
        resumable: bool = True,
    ) -> None:
        """The refusals of :meth:`create` that depend on what ``path`` holds."""
        if resume and not path.is_dir():
            raise JaxlrlError(
                f"nothing to resume: {marker} not found in the run folder",
                file=path,
                field="--resume",
            )
        if overwrite and not resume:
            _check_not_precious(path, "--out")
        if not path.is_dir():
            return
        nonempty = any(p.name not in _OURS_WHEN_ALONE for p in path.iterdir())
        if resume:
            if not ((path / marker).exists() or (resume_empty and not nonempty)):
                raise JaxlrlError(
                    f"nothing to resume: {marker} not found in the run folder",
                    file=path,
                    field="--resume",
                )
            link = _symlink_inside(path)
            if link is not None:
                raise JaxlrlError(
                    "the run folder holds a symbolic link (jaxlrl never writes one); "
                    "remove it or start again with --overwrite",
                    file=link,
                    field="--resume",
                )
            recorded = _read_marker(path).get("settings")
            if settings is not None and recorded is not None and recorded != settings:
                fields = differing_fields(field_hashes(recorded), field_hashes(settings))
                raise JaxlrlError(
                    f"the run was written with other settings ({', '.join(fields)}); resume "
                    "with the same arguments",
                    file=path,
                    field="--resume",
                )
        elif nonempty and not overwrite:
            raise JaxlrlError(_not_empty(resumable), file=path, field="--out")
        elif nonempty and not _is_ours(path):
            raise JaxlrlError(
                f"--overwrite empties only a jaxlrl run folder (one holding {MARKER_FILE}) "
                "or an empty one; this folder holds other files",
                file=path,
                field="--out",
            )

    @classmethod
    def open(cls, path: str | os.PathLike) -> RunDir:
        """An existing run folder (to read; it must hold ``config.json``)."""
        run = cls(path)
        if not run.config_path.is_file():
            raise JaxlrlError(f"not a run folder: {CONFIG_FILE} is missing", file=run.path)
        return run

    # ---- the folder's identity and safe writes

    def check_alive(self) -> None:
        """Raises unless the path still names the folder this run made or opened.

        Raises:
          JaxlrlError: the run folder was deleted, moved or replaced.
        """
        try:
            st = os.stat(self.path, follow_symlinks=False)
            same = (st.st_dev, st.st_ino) == self._identity and stat.S_ISDIR(st.st_mode)
        except OSError:
            same = False
        if not same:
            raise JaxlrlError(
                "the run folder was deleted or replaced while this run was using it; "
                "stopped (start again with --overwrite)",
                file=self.path,
                field="--out",
            )

    def entry(self, name: str) -> Path:
        """``path/name``, checked before use: the folder is still this run's, and the entry
        is not a symbolic link (a link is never followed, on resume neither).

        Raises:
          JaxlrlError: the folder was replaced, or ``name`` is a symbolic link.
        """
        self.check_alive()
        target = self.path
        for part in Path(name).parts:
            target = target / part
            if target.is_symlink():
                raise JaxlrlError(
                    f"{target.relative_to(self.path)} in the run folder is a symbolic link; "
                    "jaxlrl never writes through one (remove it, or start again with --overwrite)",
                    file=target,
                )
        return target

    def write_text(self, name: str, text: str) -> Path:
        """The one way a file of the run folder is written: checked (:meth:`entry`), then
        atomically (:func:`jaxlrl.textio.write_text_atomic`)."""
        return write_text_atomic(self.entry(name), text)

    def _write_marker(self, marker: dict) -> None:
        self.write_text(MARKER_FILE, json.dumps(marker, indent=2))

    def _record(self, name: str, text: str, **extra) -> None:
        """Writes ``name``, then its SHA-256 (and ``extra``) into the marker."""
        self.write_text(name, text)
        marker = _read_marker(self.path)
        marker.setdefault("files", {})[name] = {"sha256": _sha256(text.encode()), **extra}
        self._write_marker(marker)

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
        return self.entry("model")

    @property
    def fit_state_dir(self) -> Path:
        """Fit checkpoints (``--resume`` of a fit)."""
        return self.entry("fit_state")

    @property
    def policies_dir(self) -> Path:
        """Learner checkpoints written during the run (``--resume`` of a plan)."""
        return self.entry("policies")

    @property
    def policy_dir(self) -> Path:
        """The final policy (Q-tables, curves, paths)."""
        return self.entry("policy")

    @property
    def figures_dir(self) -> Path:
        return self.entry("figures")

    @property
    def animations_dir(self) -> Path:
        return self.entry("animations")

    @property
    def exports_dir(self) -> Path:
        return self.entry("exports")

    def relative(self, paths: list[str]) -> list[str]:
        """``paths`` relative to the run folder."""
        return [str(Path(p).relative_to(self.path)) for p in paths]

    # ---- config.json

    def write_config(
        self, cfg: PlanConfig, task_file: TaskFile, *, model: str | os.PathLike | None = None
    ) -> None:
        """Writes ``config.json``; on resume checks it against the interrupted run instead.

        Raises:
          JaxlrlError: on resume, the config or the tasks differ from the saved ones (the
            differing fields named).
        """
        content: dict[str, Any] = {"config": cfg.to_dict(), "tasks": task_file.to_dict()}
        if model is not None:
            content["model"] = str(model)
        now = field_hashes(content)
        if self.resume:
            saved_cfg, saved_tasks, saved_model = self.read_config()
            old: dict[str, Any] = {"config": saved_cfg.to_dict(), "tasks": saved_tasks.to_dict()}
            if saved_model is not None:
                old["model"] = str(saved_model)
            if model is None:
                old.pop("model", None)
            saved = field_hashes(old)
            fields = differing_fields(saved, now)
            if fields:
                raise JaxlrlError(
                    f"config or tasks differ from the interrupted run ({', '.join(fields)}); "
                    "resume with the same arguments",
                    file=self.config_path,
                )
            if self._config_fields is None:  # an older run: no recorded field hashes
                self._config_fields = saved
            return
        self._config_fields = now
        self._record(CONFIG_FILE, json.dumps(content, indent=2), fields=now)

    def read_config(self) -> tuple[PlanConfig, TaskFile, Path | None]:
        """``(config, tasks, model folder or None)`` from ``config.json`` (also older files
        whose learner/reward are dicts of overrides, and whose boxes, written before task files
        had ``frame``/``units``, are in the data's own frame).

        Raises:
          JaxlrlError: unreadable, of the wrong types, or changed since the run wrote it
            (its SHA-256 differs from the marker's; the changed fields are named).
        """
        file = self.config_path
        saved = read_json_table(file, "run config")
        for key, kind in (("config", dict), ("tasks", dict)):
            if not isinstance(saved.get(key), kind):
                raise JaxlrlError(
                    f"expected a table '{key}', got {saved.get(key)!r:.80}", file=file, field=key
                )
        self._check_recorded(file, saved)
        model = saved.get("model")
        if model is not None and not (isinstance(model, str) and model):
            raise JaxlrlError(
                f"expected a folder name, got {model!r:.80}", file=file, field="model"
            )
        try:
            cfg = _config_from_dict(saved["config"])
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

    def _check_recorded(self, file: Path, saved: dict) -> None:
        """``config.json`` against the SHA-256 and field hashes the marker recorded."""
        record = _read_marker(self.path).get("files", {}).get(CONFIG_FILE)
        if not isinstance(record, dict):
            return  # a run written before the marker recorded its files
        fields = record.get("fields") or {}
        now = field_hashes({k: saved[k] for k in ("config", "tasks", "model") if k in saved})
        changed = differing_fields(fields, now) if isinstance(fields, dict) else ["config"]
        if changed:
            raise JaxlrlError(
                f"config.json was changed after the run wrote it ({', '.join(changed)}): it "
                "no longer describes the run's checkpoints; restore it or start a new run",
                file=file,
                field=changed[0] if changed else "config",
            )
        self._config_fields = fields

    def config_fields(self) -> dict[str, str]:
        """The field hashes of the run's config and tasks (:func:`field_hashes`), as written
        or read by this instance (the policy records them)."""
        if self._config_fields is None:
            self.read_config()
        return dict(self._config_fields or {})

    # ---- checkpoints

    def has_model(self) -> bool:
        """Whether ``model/`` holds a finished latent-model checkpoint."""
        return checkpoint.latest_step(self.model_dir) is not None

    # ---- outputs

    def write_summary(self, summary: dict) -> Path:
        """Writes ``report.html`` (:func:`jaxlrl.pipeline.report.write_report`) and then
        ``summary.json``, each atomically, once per session: the summary is the last file
        of a run, so a run cut short never looks complete.

        Raises:
          JaxlrlError: it was already written by this :class:`RunDir`, or a number in it
            is not finite (the run failed; nothing is written).
        """
        if self._summary_written:
            raise JaxlrlError("summary.json was already written", file=self.summary_path)
        text = _finite_json(summary, self.summary_path)
        self.entry(REPORT_FILE)
        write_report(self.path, summary, kind=self.kind)
        self._record(SUMMARY_FILE, text)
        self._summary_written = True
        return self.summary_path

    def write_json(self, name: str, content: dict) -> Path:
        """Writes another JSON file of the run (``fit.json``); a non-finite number in it is
        an error (the run failed)."""
        self._record(name, _finite_json(content, self.path / name))
        return self.path / name

    def read_summary(self) -> dict:
        """``summary.json``, checked against the SHA-256 the marker recorded.

        Raises:
          JaxlrlError: not a regular file, not a JSON object, or changed since written.
        """
        return self.read_recorded_json(SUMMARY_FILE, "run summary")

    def read_recorded_json(self, name: str, what: str) -> dict:
        """A JSON object the run wrote (:meth:`write_json`), checked against its SHA-256."""
        path = self.path / name
        data = read_json_table(path, what)
        record = _read_marker(self.path).get("files", {}).get(name)
        if isinstance(record, dict):
            text = read_text(path, what, max_bytes=MAX_RUN_JSON_BYTES)
            if _sha256(text.encode()) != record.get("sha256"):
                raise JaxlrlError(
                    f"{name} was changed after the run wrote it (its SHA-256 differs)", file=path
                )
        return data


def _config_from_dict(d: dict) -> PlanConfig:
    """``config.json``'s ``config`` table through the config's own schema
    (:meth:`PlanConfig.from_dict`), its fields named as ``config.<field>``."""
    try:
        return PlanConfig.from_dict(d)
    except JaxlrlError as err:
        field = err.field if err.field == "config" else f"config.{err.field or ''}".rstrip(".")
        raise JaxlrlError(err.message, field=field) from None


def discard_refused() -> list[Path]:
    """Removes what refused runs of this process left: a run folder made in this session
    that holds nothing but the lock, the marker and ``config.json`` (the run was refused
    before it wrote anything of value) is removed (emptied, when it existed before);
    anything more is kept (``--resume`` continues it). Called by the CLI on an error.

    Returns:
      The folders removed or emptied.
    """
    removed = []
    while _FRESH:
        run = _FRESH.pop()
        try:
            run.check_alive()
            names = {p.name for p in run.path.iterdir()}
        except (JaxlrlError, OSError):
            continue
        if run._summary_written or not names <= _REFUSED_LEFTOVERS:
            continue
        for name in names - {LOCK_FILE}:
            (run.path / name).unlink()
        (run.path / LOCK_FILE).unlink(missing_ok=True)
        fd = _HELD.pop(run.path, None)
        if fd is not None:
            os.close(fd)
        if run._made:
            with contextlib.suppress(OSError):
                run.path.rmdir()
        removed.append(run.path)
    return removed


def _non_finite(value, where: str = "") -> str | None:
    """The first non-finite number in a JSON-ready value (its key path), or ``None``."""
    if isinstance(value, float) and not math.isfinite(value):
        return where or "value"
    if isinstance(value, dict):
        items = value.items()
    elif isinstance(value, list | tuple):
        items = enumerate(value)
    else:
        return None
    for k, v in items:
        found = _non_finite(v, f"{where}.{k}" if where else str(k))
        if found:
            return found
    return None


def _finite_json(content: dict, file: Path) -> str:
    """``content`` as JSON; a :class:`JaxlrlError` naming the first non-finite number (a
    fit or plan whose numbers are not finite failed: never written as a success)."""
    bad = _non_finite(content)
    if bad is not None:
        raise JaxlrlError(
            f"the run's result is not finite ({bad} = {_lookup(content, bad)}); nothing written "
            "as a success",
            file=file,
            field=bad,
        )
    return json.dumps(content, indent=2)


def _lookup(content, dotted: str):
    for part in dotted.split("."):
        content = content[int(part)] if isinstance(content, list | tuple) else content[part]
    return content


def _read_marker(path: Path) -> dict:
    """The run marker of ``path`` (``{}`` when there is none: an older run)."""
    marker = path / MARKER_FILE
    if not marker.is_file() or marker.is_symlink():
        return {}
    data = read_json_table(marker, "run marker")
    return data
