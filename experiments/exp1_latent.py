"""Experiment 1: the latent space (the paper's Figures 2/3, 5 and 6).

* Figure 2/3 analogue: standard GPLVM vs GPDM latent maps (training points, temporal lines,
  log-variance background) for 3 sequences (one per pattern) and for the whole dataset,
  with the continuity metrics printed on each panel;
* Figure 5 analogue: the GPDM map with the three patterns coloured, and poses synthesised at
  confident grid points chosen to span the space, each linked to its point;
* Figure 6 analogue: the reachable punching area (fist positions of the confident grid states
  past the paper's z > 15, inches from the pelvis, as a 3-D surface beside the data's
  end-points).

The figures are the run folders' own (``jaxlrl.pipeline.figures``).

Run: ``python experiments/exp1_latent.py [--data cmu] [--quick]``; writes
``experiments/results/exp1_<data>.json`` and ``exp1_<data>_*.png``.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from _common import parser, plan_config, write_json  # noqa: E402

from jaxlrl import latent, motion  # noqa: E402
from jaxlrl import pipeline as P  # noqa: E402
from jaxlrl.pipeline import figures as PF  # noqa: E402
from jaxlrl.pipeline.config import DEFAULT_GRID_SHAPE  # noqa: E402
from jaxlrl.viz import latent as vlat  # noqa: E402

#: Latent models compared; "gpdm-unbalanced" is Wang et al.'s MAP GPDM (λ = 1), "gpdm" the
#: balanced GPDM (λ = D/Q, Urtasun et al. 2006) the planner uses.
KINDS = ("gplvm", "gpdm", "gpdm-unbalanced")
#: Fit budget (L-BFGS iterations) of every model, unless ``--iters`` is given.
FIT_ITERS = 200


def fit_and_measure(ds, cfg, kind):
    c = dataclasses.replace(cfg, model=kind.split("-")[0])
    fit_cfg = dataclasses.replace(c.fit_config(), balanced=kind != "gpdm-unbalanced")
    t0 = time.perf_counter()
    model, info = P.fit_latent(ds, fit_cfg)
    x = np.asarray(model.x)
    mean, _ = latent.predict(model, x)
    k = min(10, max(1, int((ds.n_frames - 1) / 1.5) - 1))
    metrics = latent.continuity_metrics(ds.Y, x, ds.seq_starts, k=k, Y_rec=np.asarray(mean))
    metrics.update(
        objective=float(info.objective), fit_s=time.perf_counter() - t0, n_iters=int(info.n_iters)
    )
    grid = P.build_grid(model, ds, c)
    return model, grid, metrics


def panel_title(kind, m):
    return (
        f"{kind}: rmse {m['rmse']:.2f}, max jump {m['max_jump_ratio']:.1f}×\n"
        f"trust {m['trustworthiness']:.3f}, cont {m['continuity']:.3f}"
    )


def _grid_background(model, grid):
    """``(gx, gy, variance)`` on a grid 4× finer than the planning grid, for a smooth
    latent-map panel background."""
    return PF.fine_variance(model, *grid.axes)


def _figures_2_3(subsets, cfg, args, out, results):
    """GPLVM vs GPDM maps for each subset (one figure each); records each fit's metrics in
    ``results`` and returns ``{(subset, kind): (model, grid)}``."""
    models = {}
    for name, d in subsets.items():
        panels = []
        for kind in KINDS:
            model, grid, m = fit_and_measure(d, cfg, kind)
            models[(name, kind)] = (model, grid)
            results[f"{name}_{kind}"] = m
            print(
                f"[{name}] {kind}: "
                + ", ".join(f"{k} {v:.3f}" for k, v in m.items() if isinstance(v, float))
            )
            panels.append(
                (panel_title(kind, m), np.asarray(model.x), _grid_background(model, grid))
            )
        fig = vlat.plot_latent_maps(
            panels,
            np.asarray(d.seq_starts),
            patterns=vlat.sequence_labels(d, "pattern"),
            hands=vlat.sequence_labels(d, "hand", "left"),
        )
        fig.suptitle(
            f"GPLVM vs GPDM (balanced, unbalanced), {name} sequences ({args.data})", y=1.03
        )
        fig.savefig(out / f"exp1_{args.data}_fig2_3_{name}.png", dpi=90, bbox_inches="tight")
        plt.close(fig)
    return models


def _figure_5(ds, model, grid, out, data):
    """GPDM map (patterns coloured) + poses synthesised at confident grid points spanning the
    space (``jaxlrl.pipeline.figures.fig5_figure``, the run folders' ``fig5.png``)."""
    fig = PF.fig5_figure(ds, model, grid)
    fig.savefig(out / f"exp1_{data}_fig5.png", dpi=90, bbox_inches="tight")
    plt.close(fig)


def _figure_6(ds, model, grid, out, data):
    """The reachable punching area (``fig6_figure``: confident grid states past z > 15 in
    the paper's reading, inches from the pelvis); returns its summary for the results."""
    fist_data = motion.fk_numpy(ds.skeleton, ds.Y)[:, motion.effector_index(ds.skeleton)]
    thr = float(np.quantile(fist_data[:, 2], 0.5))
    fist = np.asarray(grid.fist)
    reach = {
        "forward_threshold": thr,
        "states_kept": int((fist[:, 2] > thr).sum()),
        "fist_min": fist.min(0).tolist(),
        "fist_max": fist.max(0).tolist(),
        "data_fist_min": fist_data.min(0).tolist(),
        "data_fist_max": fist_data.max(0).tolist(),
        "paper_threshold": PF.reach_stats(ds, model, grid),
    }
    fig = PF.fig6_figure(ds, model, grid, tasks=P.paper_task_file().tasks)
    fig.savefig(out / f"exp1_{data}_fig6.png", dpi=90, bbox_inches="tight")
    plt.close(fig)
    return reach


def _gpdm_beats_gplvm(results):
    """Per metric, whether the GPDM fit of all sequences beats the GPLVM one."""
    return {
        k: bool(results["all_gpdm"][k] > results["all_gplvm"][k])
        if k != "max_jump_ratio"
        else bool(results["all_gpdm"][k] < results["all_gplvm"][k])
        for k in ("max_jump_ratio", "trustworthiness", "continuity")
    }


def main():
    args = parser(__doc__.split("\n\n")[0]).parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    cfg = plan_config(args, grid_shape=(30, 24) if args.quick else DEFAULT_GRID_SHAPE)
    if cfg.fit_iters is None:
        cfg = dataclasses.replace(cfg, fit_iters=FIT_ITERS)
    ds = P.load_dataset(cfg)
    groups = vlat.pattern_groups(ds)
    first = [int(np.flatnonzero(groups == g)[0]) for g in np.unique(groups)]
    subsets = {"three": ds.subset(first), "all": ds}
    results = {
        "data": args.data,
        "n_frames": ds.n_frames,
        "n_sequences": ds.n_sequences,
        "fit_iters": cfg.fit_iters,
    }
    models = _figures_2_3(subsets, cfg, args, out, results)
    model, grid = models[("all", "gpdm")]
    _figure_5(ds, model, grid, out, args.data)
    results["reach"] = _figure_6(ds, model, grid, out, args.data)
    results["gpdm_beats_gplvm"] = _gpdm_beats_gplvm(results)
    write_json(out / f"exp1_{args.data}.json", results)


if __name__ == "__main__":
    main()
