"""Checkpoints: the only module that talks to orbax.

A checkpoint directory holds numbered steps; each step stores

* ``state`` — a pytree of arrays (NamedTuples of ``jax.Array``/``np.ndarray``), saved with
  ``ocp.args.StandardSave`` and restored onto a template (e.g. ``jax.eval_shape(init, ...)``)
  so NamedTuples come back as NamedTuples;
* ``meta`` — a JSON-serialisable dict (config, names, static settings) via
  ``ocp.args.JsonSave``.

Saves are atomic per step (orbax writes to a temporary folder and renames it when complete);
each finished step then gets a manifest (:data:`MANIFEST_FILE`: the size and SHA-256 of
every file of the step), written atomically, and :func:`restore` verifies it before orbax
reads a byte: a changed, missing, extra or non-regular file makes the step damaged. It falls
back to the newest step that verifies and restores cleanly when a later step is damaged,
naming what it skipped. A checkpoint folder (or its parent) that is a symbolic link is
never written through. Higher-level helpers (latent models, policies) build on
:func:`save` / :func:`restore` in their own modules.
"""

from __future__ import annotations

import hashlib
import json
import os
import stat
import warnings
from pathlib import Path
from typing import Any

import jax
import numpy as np

from jaxlrl.errors import JaxlrlError

__all__ = [
    "MANIFEST_FILE",
    "CheckpointWarning",
    "all_steps",
    "latest_step",
    "restore",
    "save",
    "verify_step",
]

#: The per-step manifest: ``{"files": {relative path: {"size": n, "sha256": hex}}}``.
MANIFEST_FILE = "jaxlrl_manifest.json"


class CheckpointWarning(UserWarning):
    """A damaged checkpoint step was skipped during restore."""


def _ocp():
    import orbax.checkpoint as ocp

    return ocp


def _manager(directory: Path, keep: int | None = None, create: bool = True):
    ocp = _ocp()
    options = ocp.CheckpointManagerOptions(max_to_keep=keep, create=create)
    return ocp.CheckpointManager(directory, options=options)


def _abs(directory: str | os.PathLike) -> Path:
    return Path(directory).expanduser().resolve()


def _writable(directory: str | os.PathLike) -> Path:
    """``directory`` made absolute for writing: neither it nor its parent may be a symbolic
    link (a planted link would send the checkpoint elsewhere)."""
    path = Path(os.path.abspath(Path(directory).expanduser()))
    for p in (path, path.parent):
        if p.is_symlink():
            raise JaxlrlError(
                "checkpoint folder is a symbolic link; jaxlrl never writes through one", file=p
            )
    return path


def _file_digest(path: Path) -> str:
    digest = hashlib.sha256()
    fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK)
    with os.fdopen(fd, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _step_files(step_dir: Path) -> dict[str, Path]:
    """Every entry under ``step_dir`` but the manifest, by relative path; raises on an entry
    that is neither a folder nor a regular file (a link, a FIFO, a device)."""
    out = {}
    for root, dirs, files in os.walk(step_dir, followlinks=False):
        for name in (*dirs, *files):
            p = Path(root) / name
            mode = os.lstat(p).st_mode
            if stat.S_ISDIR(mode):
                continue
            if not stat.S_ISREG(mode):
                raise JaxlrlError("checkpoint holds a link or special file (damaged)", file=p)
            rel = str(p.relative_to(step_dir))
            if rel != MANIFEST_FILE:
                out[rel] = p
    return out


def _write_manifest(step_dir: Path) -> None:
    files = {
        rel: {"size": p.stat().st_size, "sha256": _file_digest(p)}
        for rel, p in sorted(_step_files(step_dir).items())
    }
    tmp = step_dir / f".{MANIFEST_FILE}.tmp"
    tmp.write_text(json.dumps({"files": files}, indent=1))
    os.replace(tmp, step_dir / MANIFEST_FILE)


def verify_step(step_dir: str | os.PathLike) -> None:
    """Checks every file of a checkpoint step against its manifest.

    Raises:
      JaxlrlError: the manifest is missing or unreadable, or a file is changed (its
        SHA-256 or size), missing, extra or not a regular file — naming the file.
    """
    step_dir = Path(step_dir)
    manifest = step_dir / MANIFEST_FILE
    try:
        if not stat.S_ISREG(os.lstat(manifest).st_mode):
            raise OSError("not a regular file")
        listed = json.loads(manifest.read_bytes().decode("utf-8"))["files"]
        if not isinstance(listed, dict) or not all(isinstance(v, dict) for v in listed.values()):
            raise TypeError("files is not a table of tables")
    except (OSError, ValueError, KeyError, TypeError) as err:
        raise JaxlrlError(
            f"checkpoint manifest is missing or damaged ({err}); the step cannot be trusted",
            file=manifest,
        ) from None
    present = _step_files(step_dir)
    for rel in sorted(set(listed) | set(present)):
        if rel not in present:
            raise JaxlrlError("checkpoint file is missing (damaged)", file=step_dir / rel)
        if rel not in listed:
            raise JaxlrlError("checkpoint file is not in the manifest (damaged)", file=present[rel])
        p, want = present[rel], listed[rel]
        if p.stat().st_size != want.get("size") or _file_digest(p) != want.get("sha256"):
            raise JaxlrlError(
                "checkpoint file does not match its manifest checksum (damaged)", file=p
            )


def _to_numpy_tree(tree: Any) -> Any:
    return jax.tree_util.tree_map(lambda x: np.asarray(x), tree)


def save(
    directory: str | os.PathLike,
    step: int,
    state: Any,
    meta: dict | None = None,
    *,
    keep: int | None = 3,
) -> Path:
    """Saves ``state`` (pytree of arrays) and ``meta`` (JSON dict) as step ``step``.

    Args:
      directory: checkpoint folder (created if needed; made absolute).
      step: non-negative integer step number.
      state: pytree of arrays.
      meta: JSON-serialisable dict stored beside the arrays.
      keep: how many most recent steps to keep (``None`` keeps all).

    Returns:
      The absolute path of the written step folder.
    """
    ocp = _ocp()
    directory = _writable(directory)
    directory.mkdir(parents=True, exist_ok=True)
    mngr = _manager(directory, keep=keep)
    try:
        if int(step) in mngr.all_steps():  # re-saving a step (e.g. a resumed run's result)
            mngr.delete(int(step))
        mngr.save(
            int(step),
            args=ocp.args.Composite(
                state=ocp.args.StandardSave(_to_numpy_tree(state)),
                meta=ocp.args.JsonSave(dict(meta or {})),
            ),
        )
        mngr.wait_until_finished()
    finally:
        mngr.close()
    _write_manifest(directory / str(int(step)))
    return directory / str(int(step))


def all_steps(directory: str | os.PathLike) -> list[int]:
    """Complete steps present in ``directory`` (ascending; committed by orbax and holding
    their manifest); ``[]`` if none or missing."""
    directory = _abs(directory)
    if not directory.is_dir():
        return []
    mngr = _manager(directory, create=False)
    try:
        steps = sorted(int(s) for s in mngr.all_steps())
    finally:
        mngr.close()
    # a step without its manifest was cut short between orbax's commit and the manifest
    # (a kill): like a step orbax had not committed, it is not there
    manifests = (directory / str(s) / MANIFEST_FILE for s in steps)
    return [s for s, m in zip(steps, manifests) if m.exists() or m.is_symlink()]


def latest_step(directory: str | os.PathLike) -> int | None:
    """Newest complete step in ``directory`` or ``None``."""
    steps = all_steps(directory)
    return steps[-1] if steps else None


def _check_files(step_dir: Path) -> None:
    """Raises if an obviously required file of the step is missing or empty."""
    for item in ("state", "meta"):
        sub = step_dir / item
        if not sub.exists():
            raise JaxlrlError(f"checkpoint item '{item}' is missing", file=step_dir)
    state = step_dir / "state"
    processes = sorted(state.glob("ocdbt.process_*"))
    if processes or (state / "manifest.ocdbt").exists():
        # OCDBT: the manifests and data files must be there; checked here because a read
        # that fails inside orbax leaves tensorstore callbacks aimed at its closed event
        # loop ("RuntimeError: Event loop is closed" tracebacks)
        for manifest in [state / "manifest.ocdbt", *(p / "manifest.ocdbt" for p in processes)]:
            if not manifest.is_file() or manifest.stat().st_size == 0:
                raise JaxlrlError("checkpoint array manifest is missing or empty", file=manifest)
        data = [f for d in [state, *processes] if (d / "d").is_dir() for f in (d / "d").iterdir()]
        if not any(f.is_file() and f.stat().st_size > 0 for f in data):
            raise JaxlrlError("checkpoint array data is missing", file=state)
    meta_files = [p for p in (step_dir / "meta").rglob("*") if p.is_file()]
    if not meta_files or all(p.stat().st_size == 0 for p in meta_files):
        raise JaxlrlError("checkpoint metadata is empty (truncated save?)", file=step_dir / "meta")


def _restore_step(directory: Path, step: int, template: Any | None) -> tuple[Any, dict]:
    ocp = _ocp()
    verify_step(directory / str(step))
    _check_files(directory / str(step))
    mngr = _manager(directory, create=False)
    try:
        if template is None:
            state_args = ocp.args.StandardRestore()
        else:
            abstract = jax.tree_util.tree_map(
                lambda x: (
                    jax.ShapeDtypeStruct(np.shape(x), np.asarray(x).dtype)
                    if not isinstance(x, jax.ShapeDtypeStruct)
                    else x
                ),
                template,
            )
            state_args = ocp.args.StandardRestore(abstract)
        out = mngr.restore(
            step, args=ocp.args.Composite(state=state_args, meta=ocp.args.JsonRestore())
        )
    finally:
        mngr.close()
    state = out["state"]
    state = jax.tree_util.tree_map(lambda x: np.asarray(x), state)
    return state, dict(out["meta"] or {})


def restore(
    directory: str | os.PathLike,
    template: Any | None = None,
    *,
    step: int | None = None,
    fallback: bool = True,
) -> tuple[Any, dict, int]:
    """Restores a step saved by :func:`save`.

    Args:
      directory: checkpoint folder.
      template: pytree with the saved structure (arrays or ``jax.ShapeDtypeStruct``);
        NamedTuples in it come back as NamedTuples. ``None`` restores nested dicts.
      step: which step; ``None`` means the newest one that restores cleanly.
      fallback: with ``step=None``, skip damaged newer steps (with a
        :class:`CheckpointWarning`) instead of failing.

    Returns:
      ``(state, meta, step)`` with numpy arrays in ``state``.

    Raises:
      JaxlrlError: the folder is missing, holds no complete step, or the step is damaged.
    """
    directory = _abs(directory)
    if directory.is_file():
        raise JaxlrlError("is a file; expected a checkpoint folder", file=directory)
    if not directory.is_dir():
        raise JaxlrlError("checkpoint directory does not exist", file=directory)
    steps = all_steps(directory)
    if not steps:
        unlisted = sorted(
            p.name for p in directory.iterdir() if p.name.isdigit() and (p / "state").is_dir()
        )
        why = (
            f"step(s) {', '.join(unlisted)} hold no {MANIFEST_FILE}: written by a jaxlrl "
            "older than checkpoint manifests, or the save was cut short; run it again"
            if unlisted
            else "empty or interrupted save"
        )
        raise JaxlrlError(f"no complete checkpoint step found ({why})", file=directory)
    if step is not None:
        if step not in steps:
            raise JaxlrlError(f"step {step} not found; available steps: {steps}", file=directory)
        candidates = [step]
    else:
        candidates = steps[::-1] if fallback else steps[-1:]
    errors = []
    for s in candidates:
        try:
            state, meta = _restore_step(directory, s, template)
        except JaxlrlError as err:
            errors.append(f"step {s} ({directory / str(s)}): {err}")
        except Exception as err:  # orbax/tensorstore raise many types for damaged files
            first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
            errors.append(f"step {s} ({directory / str(s)}): {type(err).__name__}: {first[:300]}")
        else:
            if errors:
                warnings.warn(
                    f"{directory}: skipped damaged checkpoint step(s): "
                    + "; ".join(errors)
                    + f"; restored step {s}",
                    CheckpointWarning,
                    stacklevel=2,
                )
            return state, meta, s
    raise JaxlrlError("checkpoint cannot be restored: " + "; ".join(errors), file=directory)
