"""Saving and loading fitted latent models and fit states (built on :mod:`jaxlrl.checkpoint`).

A model checkpoint stores the model kind's arrays (:attr:`~jaxlrl.latent.model.ModelKind.arrays`:
latents, parameters, standardiser, cached Cholesky factors) as the orbax state and, as JSON
meta, the model spec, the fit config, the dataset description (skeleton reference, channel
names, ...), the arrays' shapes and anything extra. Restoring gives the very same arrays,
hence bit-identical predictions. Checkpoints of layout ``jaxlrl.latent.model/1`` (every
kind's arrays in one record, the unused ones zero-size) and those written before the
hyperparameters had names (``log_ky`` / ``log_kx`` vectors) load too.

A fit-state checkpoint (:func:`fit_checkpointer`, :func:`restore_fit_state`) stores the
:class:`~jaxlrl.latent.fit.FitState` of every restart after each chunk, so an interrupted
:func:`~jaxlrl.latent.fit.fit` continues bit-identically:

    model, info = fit(y, starts, cfg, on_chunk=fit_checkpointer(folder, cfg),
                      initial=restore_fit_state(folder, cfg, y, starts))
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable

import jax
import numpy as np

from jaxlrl import checkpoint
from jaxlrl.errors import JaxlrlError
from jaxlrl.latent.fit import FitConfig, FitState, initial_state, prepare
from jaxlrl.latent.gplvm import GPParams
from jaxlrl.latent.kernels import DynParams, RBFParams
from jaxlrl.latent.model import MODELS, LatentArrays, LatentModel, ModelSpec, kind_of
from jaxlrl.latent.sparse import SparseParams

__all__ = [
    "save_model",
    "load_model",
    "FORMAT",
    "READABLE_FORMATS",
    "fit_checkpointer",
    "restore_fit_state",
]

#: Identifies the checkpoint layout written by :func:`save_model` (``/2``: each kind's own
#: arrays; ``/1``: the union of every kind's arrays).
FORMAT = "jaxlrl.latent.model/2"
#: The layouts :func:`load_model` reads.
READABLE_FORMATS = ("jaxlrl.latent.model/1", FORMAT)


def _jsonable(d):
    return json.loads(
        json.dumps(d, default=lambda o: o.tolist() if hasattr(o, "tolist") else str(o))
    )


def save_model(
    directory,
    model: LatentModel,
    *,
    config,
    dataset_meta: dict | None = None,
    step: int = 0,
    extra: dict | None = None,
):
    """Writes ``model`` to ``directory`` as checkpoint step ``step``.

    Args:
      directory: checkpoint folder (created if needed).
      model: the fitted model.
      config: the :class:`~jaxlrl.latent.fit.FitConfig` it was fitted with.
      dataset_meta: JSON-serialisable description of the data (e.g. ``Dataset.meta_dict()``,
        which holds the skeleton).
      step: checkpoint step number.
      extra: further JSON-serialisable information (metrics, objective, ...).

    Returns:
      The path of the written step folder.
    """
    cfg = config.to_dict() if hasattr(config, "to_dict") else dict(config)
    meta = _jsonable(
        {
            "format": FORMAT,
            "spec": model.spec.to_dict(),
            "config": cfg,
            "dataset": dataset_meta,
            "extra": extra or {},
            "shapes": {
                k: list(np.shape(v))
                for k, v in zip(model.arrays._fields, model.arrays)
                if k != "params"
            },
        }
    )
    return checkpoint.save(directory, step, _to_state(model.arrays), meta, keep=None)


def _to_state(arrays: LatentArrays) -> dict:
    """Checkpoint state: the non-empty arrays (orbax cannot store zero-size ones; their
    shapes are in the meta)."""
    state = {"params": jax.tree_util.tree_map(np.asarray, arrays.params)}
    for k, v in zip(arrays._fields, arrays):
        if k != "params" and np.size(v) > 0:
            state[k] = np.asarray(v)
    return state


def _arrays_type(spec: ModelSpec) -> type:
    kind = kind_of(spec)
    return kind.sparse_arrays if spec.sparse else kind.arrays


def _from_state(state: dict, shapes: dict, cls: type) -> LatentArrays:
    """The ``cls`` arrays from a checkpoint state (restored without a template, so
    ``params`` is a dict by field name); a field stored zero-size (a ``/1`` layout's
    unused array) comes back as zeros of its stored shape."""
    vals = {}
    for k in cls._fields:
        if k == "params":
            continue
        dtype = np.int32 if k == "seq_starts" else np.float64
        vals[k] = state[k] if k in state else np.zeros(shapes[k], dtype)
    return cls(params=_params_from_state(state["params"]), **vals)


def _params_from_state(p: dict) -> GPParams:
    """:class:`GPParams` from a restored dict: named hyperparameters, or the ``[4]`` vectors
    ``log_ky`` / ``log_kx`` of checkpoints written before they had names (same order)."""
    if "log_ky" in p:
        ky, kx = RBFParams(*np.asarray(p["log_ky"])), DynParams(*np.asarray(p["log_kx"]))
    else:
        ky = RBFParams(**{k: np.asarray(p["ky"][k]) for k in RBFParams._fields})
        kx = DynParams(**{k: np.asarray(p["kx"][k]) for k in DynParams._fields})
    if "z_y" in p:  # a sparse model
        return SparseParams(x=p["x"], ky=ky, kx=kx, log_w=p["log_w"], z_y=p["z_y"], z_x=p["z_x"])
    return GPParams(x=p["x"], ky=ky, kx=kx, log_w=p["log_w"])


def load_model(directory, *, step: int | None = None) -> tuple[LatentModel, dict]:
    """Restores a model written by :func:`save_model` (layouts :data:`READABLE_FORMATS`).

    Returns:
      ``(model, meta)``; ``meta`` holds ``spec``, ``config``, ``dataset``, ``extra``.

    Raises:
      JaxlrlError: the folder is missing, holds no model, or the checkpoint is damaged.
    """
    directory = os.fspath(directory)
    state, meta, _ = checkpoint.restore(directory, None, step=step)
    if meta.get("format") not in READABLE_FORMATS or "spec" not in meta or "shapes" not in meta:
        raise JaxlrlError(
            f"not a latent-model checkpoint (format {meta.get('format')!r}, expected one of "
            f"{READABLE_FORMATS})",
            file=directory,
        )
    spec = _checked_spec(meta, directory)
    cls = _arrays_type(spec)
    _check_kind(spec, cls, state, meta["shapes"], directory)
    try:
        arrays = _from_state(state, meta["shapes"], cls)
        _check_shapes(arrays, meta["shapes"], directory)
    except (KeyError, TypeError, ValueError) as err:
        raise JaxlrlError(f"latent-model checkpoint is damaged: {err}", file=directory) from None
    leaves = jax.tree_util.tree_leaves(arrays)
    if not all(np.all(np.isfinite(l)) for l in leaves if np.issubdtype(l.dtype, np.floating)):
        raise JaxlrlError(
            "latent-model checkpoint holds non-finite values (damaged)", file=directory
        )
    q = int(np.shape(arrays.x)[1])
    if spec.latent_dim != q:
        raise JaxlrlError(
            f"spec says latent_dim {spec.latent_dim} but the latents have {q} columns",
            file=directory,
            field="spec.latent_dim",
        )
    arrays = jax.tree_util.tree_map(jax.numpy.asarray, arrays)
    return LatentModel(arrays=arrays, spec=spec), meta


def _check_shapes(arrays: LatentArrays, shapes: dict, directory) -> None:
    """Every array has the shape the meta records (``params.x [N, Q]``, ``params.log_w
    [D]`` from those of ``x`` and ``y``)."""
    n, q = shapes["x"]
    expected = {k: shapes[k] for k in arrays._fields if k != "params"}
    expected["params.x"], expected["params.log_w"] = [n, q], [shapes["y"][1]]
    for name, shape in expected.items():
        obj = arrays.params if name.startswith("params.") else arrays
        got = list(np.shape(getattr(obj, name.split(".")[-1])))
        if got != list(shape):
            raise JaxlrlError(
                f"array '{name}' has shape {got}, expected {list(shape)}",
                file=directory,
                field=name,
            )


def _check_kind(spec: ModelSpec, cls: type, state: dict, shapes: dict, directory) -> None:
    """The stored arrays are those of the spec's kind: every field of ``cls`` non-empty (a
    ``/1`` layout stored the other kinds' arrays zero-size) and no other non-empty array.

    Raises:
      JaxlrlError: a spec that does not describe the stored arrays (a tampered meta).
    """
    fields = set(cls._fields) - {"params"}
    empty = sorted(k for k in fields if k in shapes and 0 in list(shapes[k]))
    foreign = sorted(k for k in state if k != "params" and k not in fields)
    if empty or foreign:
        raise JaxlrlError(
            f"model kind {spec.model!r} does not match the stored arrays (stored "
            f"{foreign or 'none'} beyond its own, empty {empty or 'none'}); the checkpoint "
            "metadata was changed",
            file=directory,
            field="spec.model",
        )


def _checked_spec(meta: dict, directory) -> ModelSpec:
    """The checkpoint's :class:`ModelSpec`, checked against its fit config: the model kind
    (the config's ``model`` the same), ``latent_dim`` and ``order`` positive integers.

    Raises:
      JaxlrlError: a spec that is not one (a tampered meta).
    """
    raw = meta["spec"]
    if not isinstance(raw, dict):
        raise JaxlrlError(f"expected a table as the model spec, got {raw!r}", file=directory)
    spec = ModelSpec.from_dict(raw)
    kind = spec.model
    if not isinstance(kind, str) or kind not in MODELS:
        raise JaxlrlError(
            f"expected a model kind in {MODELS}, got {kind!r}", file=directory, field="spec.model"
        )
    cfg = meta.get("config")
    if isinstance(cfg, dict) and "model" in cfg and cfg["model"] != kind:
        raise JaxlrlError(
            f"model kind {kind!r} in the spec differs from {cfg['model']!r} in the fit config "
            "(tampered checkpoint metadata)",
            file=directory,
            field="spec.model",
        )
    for name, value in (("latent_dim", spec.latent_dim), ("order", spec.order)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise JaxlrlError(
                f"expected a positive integer, got {value!r}", file=directory, field=f"spec.{name}"
            )
    if spec.sparse and kind_of(spec).sparse_arrays is None:
        raise JaxlrlError(
            f"model kind {kind!r} has no sparse variant, the spec says sparse {spec.sparse}",
            file=directory,
            field="spec.sparse",
        )
    return spec


# ---------------------------------------------------------------------------------------
# fit-state checkpoints (the hooks of jaxlrl.latent.fit.fit)


def _cfg_json(cfg: FitConfig) -> dict:
    return json.loads(json.dumps(cfg.to_dict()))


def _stored_cfg(raw) -> dict | None:
    """A fit-state checkpoint's config with the defaults of fields added since it was
    written (``None``: not a config)."""
    if not isinstance(raw, dict):
        return None
    try:
        return _cfg_json(FitConfig.from_dict(raw))
    except JaxlrlError:
        return raw


def _fit_state_tree(st: FitState) -> dict:
    return {"loop": jax.tree_util.tree_map(np.asarray, st.loop), "retries": np.asarray(st.retries)}


def fit_checkpointer(directory, cfg: FitConfig, *, keep: int = 2) -> Callable[[FitState], None]:
    """An ``on_chunk`` hook for :func:`~jaxlrl.latent.fit.fit` that saves the fit state to
    ``directory`` as step ``state.chunk`` (the newest ``keep`` steps are kept), with
    ``cfg`` as meta so :func:`restore_fit_state` can refuse another configuration."""
    meta = {"config": _cfg_json(cfg)}

    def save(st: FitState) -> None:
        checkpoint.save(
            directory, st.chunk, _fit_state_tree(st), {**meta, "chunk": st.chunk}, keep=keep
        )

    return save


def restore_fit_state(directory, cfg: FitConfig, y, seq_starts) -> FitState | None:
    """The newest fit state in ``directory`` (for ``fit(..., initial=)``), or ``None`` when
    there is none yet (nothing to resume: start afresh).

    Raises:
      JaxlrlError: the checkpoint was written with another configuration, or is damaged.
    """
    if directory is None or checkpoint.latest_step(directory) is None:
        return None
    template = initial_state(prepare(y, seq_starts, cfg), cfg)
    restored, meta, step = checkpoint.restore(directory, _fit_state_tree(template))
    if _stored_cfg(meta.get("config")) != _cfg_json(cfg):
        raise JaxlrlError(
            f"the checkpoint was written with a different configuration: {meta.get('config')}",
            file=directory,
            field="config",
        )
    return FitState(
        loop=jax.tree_util.tree_map(jax.numpy.asarray, restored["loop"]),
        retries=np.asarray(restored["retries"]),
        chunk=int(step),
    )
