"""Data and latent model of a run: the dataset a config names, the fit (the pipeline's only
``latent.fit`` call, checkpointed into a :class:`~jaxlrl.pipeline.rundir.RunDir`), and the
dataset stored with a model checkpoint.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import time
from pathlib import Path
from typing import NamedTuple

import numpy as np

from jaxlrl import latent, motion
from jaxlrl.errors import JaxlrlError
from jaxlrl.latent import FitConfig, FitInfo, LatentModel
from jaxlrl.motion import Dataset
from jaxlrl.pipeline.config import PlanConfig
from jaxlrl.pipeline.rundir import RunDir

__all__ = [
    "FitOutcome",
    "ModelSource",
    "dataset_from_model",
    "fit_into",
    "fit_latent",
    "fit_metrics",
    "info_dict",
    "load_dataset",
    "load_model_and_dataset",
    "model_dir",
    "save_model",
]


class FitOutcome(NamedTuple):
    """A fitted (or restored) latent model.

    Attributes:
      model: the latent model.
      info: ``{"objective", "n_iters", "converged", "stop_reason", "message"}``
        (``stop_reason``: ``ftol`` | ``gtol`` | ``iteration_cap`` | ``nonfinite``; absent
        from models saved before it existed).
      seconds: fit wall time (0 when restored from a finished checkpoint).
    """

    model: LatentModel
    info: dict
    seconds: float


def load_dataset(cfg: PlanConfig) -> Dataset:
    """The dataset the config's source names (:func:`jaxlrl.motion.load_dataset`)."""
    return motion.load_dataset(cfg.source)


_INFO_KEYS = ("objective", "n_iters", "converged", "stop_reason", "message")


def info_dict(info: FitInfo) -> dict:
    """JSON-ready summary of a :class:`~jaxlrl.latent.FitInfo`."""
    return {
        "objective": float(info.objective),
        "n_iters": int(info.n_iters),
        "converged": bool(info.converged),
        "stop_reason": str(info.stop_reason),
        "message": str(info.message),
    }


def fit_latent(
    dataset: Dataset,
    fit_cfg: FitConfig | PlanConfig,
    *,
    progress: bool = False,
    run: RunDir | None = None,
) -> tuple[LatentModel, FitInfo]:
    """Fits a latent model on ``dataset`` (the pipeline's only call of ``latent.fit``).

    Args:
      dataset: the training data (``Y [N, D]``, ``seq_starts [P]``).
      fit_cfg: the fit settings (a :class:`PlanConfig` gives its :meth:`~PlanConfig.fit_config`).
      progress: tqdm bar over iterations.
      run: checkpoint the fit into ``run.fit_state_dir``; with ``run.resume`` continue from
        its last chunk.

    Returns:
      ``(model, info)``.
    """
    if isinstance(fit_cfg, PlanConfig):
        fit_cfg = fit_cfg.fit_config()
    initial, save = None, None
    if run is not None:
        if run.resume:
            initial = latent.restore_fit_state(
                run.fit_state_dir, fit_cfg, dataset.Y, dataset.seq_starts
            )
        save = latent.fit_checkpointer(run.fit_state_dir, fit_cfg)
    with latent.tqdm_progress(fit_cfg) if progress else contextlib.nullcontext() as bar:
        return latent.fit(
            dataset.Y,
            dataset.seq_starts,
            fit_cfg,
            initial=initial,
            on_chunk=latent.chain(bar, save),
        )


def fit_into(
    run: RunDir, dataset: Dataset, fit_cfg: FitConfig, *, progress: bool = False
) -> FitOutcome:
    """Fits into ``run.model_dir`` (fit state in ``run.fit_state_dir``), or, resuming a run
    whose model is finished, loads it.

    Returns:
      A :class:`FitOutcome`.
    """
    t0 = time.perf_counter()
    if run.resume and run.has_model():
        model, meta = latent.load_model(run.model_dir)
        extra = meta.get("extra") or {}
        info = extra.get("fit") or {k: extra[k] for k in _INFO_KEYS if k in extra}
        return FitOutcome(model, dict(info), 0.0)
    model, info = fit_latent(dataset, fit_cfg, progress=progress, run=run)
    info = info_dict(info)
    save_model(run, model, fit_cfg, dataset, extra={"fit": info})
    return FitOutcome(model, info, time.perf_counter() - t0)


def save_model(
    run: RunDir,
    model: LatentModel,
    fit_cfg: FitConfig,
    dataset: Dataset,
    extra: dict | None = None,
) -> None:
    """Writes the latent model (with its dataset description) to ``run.model_dir``,
    replacing one a resumed fit finalises again."""
    target = run.model_dir
    if target.exists():
        shutil.rmtree(target)
    latent.save_model(target, model, config=fit_cfg, dataset_meta=dataset.meta_dict(), extra=extra)


def fit_metrics(model: LatentModel, dataset: Dataset, *, k: int | None = None) -> dict:
    """Reconstruction and continuity of a fitted model (``latent.continuity_metrics``)."""
    x = np.asarray(model.x)
    mean, _ = latent.predict(model, x)
    kw = {} if k is None else {"k": k}
    return latent.continuity_metrics(dataset.Y, x, dataset.seq_starts, Y_rec=np.asarray(mean), **kw)


def model_dir(path: str | os.PathLike) -> Path:
    """The latent-model checkpoint folder in ``path`` (a run / fit folder or the checkpoint)."""
    path = Path(path).expanduser().resolve()
    if (path / "model").is_dir():
        return path / "model"
    if not path.exists():
        raise JaxlrlError("model folder does not exist", file=path, field="--model")
    return path


def dataset_from_model(model: LatentModel, meta: dict) -> Dataset:
    """The training :class:`~jaxlrl.motion.Dataset` stored with a latent-model checkpoint."""
    dmeta = meta.get("dataset")
    if not dmeta or "skeleton" not in dmeta:
        raise JaxlrlError(
            "model checkpoint has no dataset description (skeleton, guard frame)", field="dataset"
        )
    a = model.arrays
    std, mean = np.asarray(a.std), np.asarray(a.mean)
    Y = np.asarray(a.y) * std + mean
    return Dataset.from_parts(
        {"Y": Y, "seq_starts": np.asarray(a.seq_starts), "mean": mean, "std": std}, dmeta
    )


class ModelSource(NamedTuple):
    """A latent-model checkpoint, loaded.

    Attributes:
      model: the latent model.
      dataset: its training data (stored with the checkpoint).
      path: the checkpoint folder.
    """

    model: LatentModel
    dataset: Dataset
    path: Path


def load_model_and_dataset(path: str | os.PathLike) -> ModelSource:
    """The latent model in ``path`` (a fit / run folder or the checkpoint) and its data."""
    mdir = model_dir(path)
    model, meta = latent.load_model(mdir)
    return ModelSource(model, dataset_from_model(model, meta), mdir)
