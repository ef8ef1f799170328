"""The paper's Figures 2/3 for a run: standard GPLVM vs GPDM latent maps, fitted to three
sequences (one per pattern) and to all of them, with their continuity numbers.

The comparison fits are checkpointed in the run folder (``compare/<subset>_<kind>/``) so
``jaxlrl render`` redraws the figure from them; the run's own model stands in for its kind
on all sequences.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from jaxlrl import latent
from jaxlrl.errors import JaxlrlError
from jaxlrl.latent import FitConfig, LatentModel, grid_points, predict
from jaxlrl.motion import Dataset
from jaxlrl.pipeline.fitting import fit_latent, fit_metrics

__all__ = ["COMPARE_DIR", "KINDS", "SUBSETS", "compare_models", "dispatch_var_grids", "draw_fig2_3"]

#: Folder of the comparison checkpoints inside a run folder.
COMPARE_DIR = "compare"
#: Latent models compared (columns of Figure 2/3).
KINDS = ("gplvm", "gpdm")
#: Data subsets compared (rows): the first sequence of each pattern, and all sequences.
SUBSETS = ("three", "all")
_FINE_SHAPE = (120, 96)


def _subset(dataset: Dataset, name: str) -> Dataset:
    if name == "all":
        return dataset
    pats = [str(lab.get("pattern", "?")) for lab in dataset.labels]
    first = sorted({p: i for i, p in reversed(list(enumerate(pats)))}.values())
    return dataset.subset(first[:3])


def _metrics(model: LatentModel, data: Dataset) -> dict:
    k = min(10, max(1, int((data.n_frames - 1) / 1.5) - 1))
    return fit_metrics(model, data, k=k)


def compare_models(
    run_path: str | Path,
    dataset: Dataset,
    model: LatentModel,
    fit_cfg: FitConfig,
    *,
    fit: bool = True,
) -> dict:
    """The Figure 2/3 models of a run: ``{(subset, kind): (model, data, metrics)}``.

    Args:
      run_path: the run folder (checkpoints in ``compare/``).
      dataset: the run's training data.
      model: the run's model (used for its own kind on all sequences).
      fit_cfg: the run's fit settings (the comparison fits use them with the other kind).
      fit: fit (and checkpoint) what ``compare/`` lacks; ``False``: only what is there.

    Returns:
      The models found or fitted (empty when ``fit`` is off and none are stored).
    """
    root = Path(run_path) / COMPARE_DIR
    out = {}
    for sub in SUBSETS:
        data = _subset(dataset, sub)
        for kind in KINDS:
            if sub == "all" and kind == model.spec.model:
                m = model
            else:
                folder = root / f"{sub}_{kind}"
                m = None
                if folder.is_dir():
                    try:
                        m, _ = latent.load_model(folder)
                    except JaxlrlError:
                        m = None
                if m is None:
                    if not fit:
                        continue
                    cfg = dataclasses.replace(fit_cfg, model=kind)
                    try:
                        m, info = fit_latent(data, cfg)
                    except JaxlrlError:  # a subset this model cannot fit: no panel for it
                        continue
                    latent.save_model(
                        folder,
                        m,
                        config=cfg,
                        dataset_meta=data.meta_dict(),
                        extra={"fit": {"objective": float(info.objective)}},
                    )
            out[(sub, kind)] = (m, data, _metrics(m, data))
    return out


def _var_grid(m: LatentModel) -> tuple:
    """``(gx, gy, var)``: the panel's confidence grid; ``var`` is the dispatched (not yet
    awaited) prediction, so several models' grids compute while the caller draws."""
    gx, gy, pts = grid_points(np.asarray(m.x), shape=_FINE_SHAPE, margin=0.1)
    _, var = predict(m, np.asarray(pts, np.asarray(m.x).dtype))
    return gx, gy, var


def dispatch_var_grids(models: dict) -> dict:
    """The confidence grid of every Figure 2/3 model, ``{(subset, kind): (gx, gy, var)}``,
    dispatched at once (JAX computes them asynchronously; :func:`draw_fig2_3` waits)."""
    return {key: _var_grid(m) for key, (m, _, _) in models.items()}


def draw_fig2_3(models: dict, var_grids: dict | None = None):
    """Rows: three sequences, all sequences; columns: GPLVM, GPDM (the kinds present). Each
    panel: the training latents in temporal order over the confidence map, the continuity
    numbers in its title.

    Args:
      models: :func:`compare_models`' result.
      var_grids: ``{(subset, kind): (gx, gy, var [S])}`` confidence grids to draw (e.g.
        :func:`dispatch_var_grids`' or the run's own finer one); missing keys are computed.
    """
    from jaxlrl.viz import latent as vlat

    grids = dict(var_grids or {})
    grids.update(dispatch_var_grids({k: v for k, v in models.items() if k not in grids}))
    panels = []
    for sub in SUBSETS:
        for kind in KINDS:
            if (sub, kind) not in models:
                continue
            m, data, met = models[(sub, kind)]
            title = (
                f"{kind.upper()}, {'3' if sub == 'three' else 'all'} sequences "
                f"({data.n_sequences}, N = {data.n_frames})\n"
                f"max jump {met['max_jump_ratio']:.1f}×, trustworthiness "
                f"{met['trustworthiness']:.3f}, continuity {met['continuity']:.3f}"
            )
            gx, gy, var = grids[(sub, kind)]
            panels.append(
                (
                    title,
                    np.asarray(m.x),
                    (gx, gy, np.asarray(var, np.float64).reshape(-1)),
                    np.asarray(data.seq_starts),
                    vlat.sequence_labels(data, "pattern"),
                    vlat.sequence_labels(data, "hand", "left"),
                )
            )
    ncols = len({k for _, k in models})
    fig = vlat.plot_latent_maps(panels, None, ncols=max(1, ncols))
    fig.suptitle(
        "Figures 2/3: standard GPLVM vs GPDM; lines join consecutive frames (arrow: last "
        "frame), max jump = largest latent step / median step",
        y=1.01,
        fontsize=10,
    )
    return fig
