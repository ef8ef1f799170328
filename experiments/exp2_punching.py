"""Experiment 2: punching targets (the paper's Figure 7 and its obstacle claim), plus the
ablation behind the paper's central claim (plan in PCA / GPLVM / GPDM latent spaces).

For each of the paper's four tasks (its boxes as written, read as inches from the pelvis, no
offset; the same boxes for every latent space): the greedy path on the latent variance
map, steps and return per episode (mean ± std over seeds), success rate, episodes to
convergence, path length, novelty of the terminal pose and whether (a)'s solution differs
from (b)'s; a stick-figure GIF of each best punch with its boxes; AMC and BVH exports.
Every latent space is planned with the same move limit as given (``move_limit_rule =
"fixed"``); each model's row records the limit the planner's default rule would choose on it
(``connected_move_limit``).

Run: ``python experiments/exp2_punching.py [--data cmu] [--quick]``; writes
``experiments/results/exp2_<data>.json``, ``exp2_<data>_*.png`` and the GPDM run folder
``experiments/results/runs/exp2_<data>/`` (GIFs, exports, checkpoints).
"""

from __future__ import annotations

import dataclasses
import shutil
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402
from _common import parser, plan_config, write_json  # noqa: E402

from jaxlrl import motion  # noqa: E402
from jaxlrl import pipeline as P  # noqa: E402
from jaxlrl.errors import JaxlrlError  # noqa: E402
from jaxlrl.pipeline.config import PAPER_READING_NOTE  # noqa: E402
from jaxlrl.pipeline.fitting import info_dict, save_model  # noqa: E402
from jaxlrl.pipeline.metrics import joint_step, path_smoothness  # noqa: E402
from jaxlrl.pipeline.plan import planned_move_limit  # noqa: E402
from jaxlrl.pipeline.runs import write_run  # noqa: E402


def _parse_args():
    p = parser(__doc__.split("\n\n")[0])
    p.add_argument("--seeds", type=int, default=32)
    p.add_argument("--models", nargs="+", default=["gpdm", "gplvm", "pca"])
    return p.parse_args()


#: Fit budget (L-BFGS iterations) of every latent space, unless ``--iters`` is given.
FIT_ITERS = 200


def _results_header(args, seeds, task_file, cfg):
    return {
        "data": args.data,
        "offset": list(task_file.offset),
        **task_file.reading.to_dict(),
        "offset_note": PAPER_READING_NOTE,
        "fit_iters": cfg.fit_iters,
        "max_move_step": cfg.max_move_step,
        "move_limit_rule": cfg.move_limit_rule,
        "seeds": seeds,
        "tasks": task_file.to_dict()["task"],
        "models": {},
    }


def _save_gpdm_run(out, data, ds, model, info, grid, result, c, task_file):
    """The GPDM run folder (model, config, figures, animations, exports) and copies of its
    figures and punch (a) GIF beside the results."""
    run = P.RunDir.create(out / "runs" / f"exp2_{data}", default_name="exp2", overwrite=True)
    save_model(run, model, c.fit_config(), ds, extra={"fit": info_dict(info)})
    run.write_config(c, task_file)
    run.write_summary(write_run(run, ds, model, grid, result, cfg=c))
    for name in ("fig6", "fig7"):
        shutil.copy(run.figures_dir / f"{name}.png", out / f"exp2_{data}_{name}.png")
    shutil.copy(run.animations_dir / "punch_a.gif", out / f"exp2_{data}_punch_a.gif")


def _plan_with(kind, args, out, cfg, ds, task_file, ref_step):
    """Fits one latent model, plans the tasks on its grid and prints the summary; returns the
    model's entry of the results."""
    c = dataclasses.replace(cfg, model=kind)
    t0 = time.perf_counter()
    model, info = P.fit_latent(ds, c)
    fit_s = time.perf_counter() - t0
    grid = P.build_grid(model, ds, c)
    # what the planner's own rule would plan with here (the ablation plans with the same
    # fixed limit on every latent space)
    rule = dataclasses.replace(c, move_limit_rule="connected")
    connected = planned_move_limit(model, ds, grid, rule)
    try:
        result = P.plan(model, ds, grid, task_file, c)
    except JaxlrlError as err:  # e.g. a box this latent space cannot reach: report it
        print(f"== {kind}: {err}")
        return {"error": str(err), "fit_s": fit_s, "connected_move_limit": connected}
    summary = result.summary()
    summary["connected_move_limit"] = connected
    for row, o in zip(summary["tasks"], result.outcomes):
        row.update(path_smoothness(o.joints, ref_step))
    summary.update(
        fit_s=fit_s,
        objective=float(info.objective),
        fit_iters=int(info.n_iters),
        fit_converged=bool(info.converged),
    )
    print(f"== {kind} (fit {fit_s:.1f} s, plan {result.wall_s:.1f} s)")
    print(P.summary_table(summary))
    if kind == "gpdm":
        _save_gpdm_run(out, args.data, ds, model, info, grid, result, c, task_file)
    return summary


def _table(models: dict) -> str:
    """The README's Experiment 2 table (Markdown) from the results' ``models``."""
    head = (
        "| model | task | success | converged (median / p95) | return / optimum | at optimum "
        "| moves | max step | var q | new (novelty) |"
    )
    lines = [head, "|---" * 10 + "|"]
    for kind, m in models.items():
        if "error" in m:
            lines.append(f"| {kind} | — | {m['error']} |||||||")
            continue
        for r in m["tasks"]:
            ratio = "—" if r["return_ratio"] is None else f"{r['return_ratio']:.3f}"
            lines.append(
                f"| {kind} | {r['name']} | {r['success_rate']:.0%} | "
                f"{r['converged_episode']:.0f} / {r['converged_episode_p95']:.0f} | {ratio} | "
                f"{r['optimal_fraction']:.0%} | {r['path_length']} | {r['max_pose_step']:.2f} | "
                f"{r['path_variance_quantile']:.2f} | {r['terminal_is_new']} "
                f"({r['terminal_novelty']:.2f}) |"
            )
        lines.append(f"| {kind} | (a) ≠ (b) | {m.get('a_differs_from_b')} ||||||||")
    return "\n".join(lines)


def main():
    args = _parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    seeds = 8 if args.quick else args.seeds
    learner = {"episodes": 100} if args.quick else {}
    # the ablation compares latent spaces under one move limit (2 frame steps as given, not
    # raised where it splits a space's confident region: that split is what it measures)
    cfg = plan_config(args, seeds=seeds, learner=learner, move_limit_rule="fixed")
    if cfg.fit_iters is None:
        cfg = dataclasses.replace(cfg, fit_iters=FIT_ITERS)
    ds = P.load_dataset(cfg)
    task_file = P.paper_task_file(seeds=seeds)
    data_joints = motion.fk_numpy(ds.skeleton, ds.Y)
    ref_step = joint_step(data_joints, np.asarray(ds.seq_starts))
    results = _results_header(args, seeds, task_file, cfg)
    for kind in args.models:
        results["models"][kind] = _plan_with(kind, args, out, cfg, ds, task_file, ref_step)
    results["table_markdown"] = _table(results["models"])
    print(results["table_markdown"])
    write_json(out / f"exp2_{args.data}.json", results)


if __name__ == "__main__":
    main()
