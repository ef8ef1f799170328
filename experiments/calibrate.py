"""Calibration of the variance reward: success, return against the exact optimum, path
confidence, smoothness and length of the best paths against the confidence penalty.

One GPDM (the experiments' 200 L-BFGS iterations) and the planner's grid (60×48, moves of at
most two frame steps); the paper's four tasks
(its boxes, inches from the pelvis); 32 seeds per task with the planner's learner settings.
For each reward setting it reports, per task, the success rate, the best learner's return
over the optimum (value iteration on the same rewards), where the best path's least
confident state falls among the variances at the training latents (``path_variance_quantile``;
≤ 0.95 is "confident"), the largest pose step over the data's frame step, and the moves; it
also reports the same numbers for the optimum's own path, which says what the reward asks
for, apart from how well the learners find it. "Confident" is measured against the grid
variance at the training latents (``pipeline.confidence_reference``), the resolution the
planner sees.

The learners are calibrated the same way: with the planner's reward, the paper's constant
α, ε from ``Q = 0``, the earlier decaying-ε default, and optimistic starts by λ and ε decay,
each with the fraction of seeds whose greedy return settles by episode 100 (``learners`` in
the JSON). Last, the exact optimum's path per grid and move limit (``grids``): the grid and
the move limit set how smooth a path can be at all.

Run: ``python experiments/calibrate.py [--data cmu] [--iters N]``; writes
``experiments/results/calibrate_<data>.json`` and ``calibrate_<data>.png``.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from _common import parser, plan_config, write_json  # noqa: E402

from jaxlrl import motion, rl  # noqa: E402
from jaxlrl import pipeline as P  # noqa: E402
from jaxlrl.errors import JaxlrlError  # noqa: E402
from jaxlrl.pipeline.config import learner_config, reward_config  # noqa: E402
from jaxlrl.pipeline.metrics import joint_step, path_smoothness  # noqa: E402
from jaxlrl.pipeline.plan import prepare_tasks  # noqa: E402

FIT_ITERS = 200
#: (label, reward overrides): the paper-style linear term, no variance reward, then the
#: graded excess term (weight 1) with a growing confidence penalty (the planner's: 1)
SETTINGS = (
    ("linear w=1", {"variance_scale": "linear", "variance_weight": 1.0, "confidence_penalty": 0}),
    ("none", {"variance_scale": "excess", "variance_weight": 0.0, "confidence_penalty": 0.0}),
    ("excess c=0", {"variance_scale": "excess", "variance_weight": 1.0, "confidence_penalty": 0}),
    ("excess c=1", {"variance_scale": "excess", "variance_weight": 1.0, "confidence_penalty": 1}),
    ("excess c=2", {"variance_scale": "excess", "variance_weight": 1.0, "confidence_penalty": 2}),
    ("excess c=4", {"variance_scale": "excess", "variance_weight": 1.0, "confidence_penalty": 4}),
)

#: The former planner learner (constant optimistic Q = 10, α = 0.5, λ = 0.5): the base of the
#: rows that vary one of its settings.
_FORMER = {
    "q_init_rule": "constant",
    "q_init": 10.0,
    "alpha": 0.5,
    "lam": 0.5,
    "epsilon": 0.02,
    "epsilon_decay": 0.9,
}

#: (label, learner overrides of the planner's defaults), each with the planner's reward: the
#: paper's constants, the earlier decaying-ε default, the constant optimistic start by λ, the
#: former planner learner, the reach bound with the former ε and the planner's (the reach
#: bound, α = 1, λ = 0, ε = 0)
LEARNERS = (
    (
        "paper: Q0=0, a=.3, e=.1, l=.95",
        {**_FORMER, "q_init": 0.0, "alpha": 0.3, "epsilon": 0.1, "epsilon_decay": 1.0, "lam": 0.95},
    ),
    (
        "Q0=0, e=.3x.985, l=.95, 400 ep",
        {
            **_FORMER,
            "q_init": 0.0,
            "epsilon": 0.3,
            "epsilon_decay": 0.985,
            "lam": 0.95,
            "episodes": 400,
        },
    ),
    ("Q0=10, l=.95", {**_FORMER, "lam": 0.95}),
    ("Q0=10, l=.3", {**_FORMER, "lam": 0.3}),
    ("Q0=10, l=.5, e=.02x.95", {**_FORMER, "epsilon_decay": 0.95}),
    ("former: Q0=10, a=.5, l=.5, e=.02x.9", dict(_FORMER)),
    ("reach bound, a=1, l=0, e=.02x.9", {"epsilon": 0.02, "epsilon_decay": 0.9}),
    ("planner: reach bound, a=1, l=0, e=0", {}),
)

#: (grid, move limit in frame steps) the exact optimum is measured on: the earlier 50 × 40
#: grid with and without the limit, the planner's 60 × 48 with and without it, and finer
GRIDS = (
    ((50, 40), None),
    ((50, 40), 2.0),
    ((60, 48), None),
    ((60, 48), 2.0),
    ((75, 60), 2.0),
    ((100, 80), 2.0),
)


def _grids(model, ds, cfg, task_file, step) -> list[dict]:
    """The exact optimum's path (planner's reward) per grid and move limit, tasks in file
    order; a task the limit cuts off from the start is recorded with the planner's error."""
    rows = []
    for shape, limit in GRIDS:
        c = dataclasses.replace(cfg, grid_shape=shape, max_move_step=limit, move_limit_rule="fixed")
        grid = P.build_grid(model, ds, c)
        tasks = []
        for t in range(len(task_file.tasks)):
            try:
                prep = prepare_tasks(model, ds, grid, _one_task(task_file, t), c)
            except JaxlrlError as err:
                tasks.append({"success": False, "unreachable": err.message})
                continue
            tasks.append(_optimum_paths(prep, grid, step)[0])
        rows.append({"grid_shape": list(shape), "max_move_step": limit, "tasks": tasks})
        print(shape, limit, rows[-1]["tasks"])
    return rows


def _one_task(task_file, t: int):
    """The task file with task ``t`` only."""
    return dataclasses.replace(
        task_file, tasks=(task_file.tasks[t],), starts=(task_file.starts[t],)
    )


def _optimum_paths(prep, grid, step) -> list[dict]:
    """Quantile, largest step and moves of the greedy path under the exact optimum."""
    opt = rl.value_iteration(prep.mdp, rl.stack_tasks(prep.compiled), prep.learner_config.gamma)
    rows = []
    for t, task in enumerate(prep.compiled):
        path, n, ok = rl.greedy_path(prep.mdp, task, opt.q[t], int(prep.starts[t]), 201)
        path = np.asarray(path)[: int(n)]
        worst = np.asarray(grid.variance)[path].max()
        q = np.searchsorted(prep.data_variance, worst, side="right") / prep.data_variance.size
        smooth = path_smoothness(np.asarray(grid.joints)[path], step)
        rows.append(
            {
                "success": bool(ok),
                "moves": len(path) - 1,
                "path_variance_quantile": float(q),
                "max_pose_step": smooth["max_pose_step"],
            }
        )
    return rows


def _one(label, reward, model, ds, grid, cfg, task_file, step, learner=None) -> dict:
    c = dataclasses.replace(
        cfg, reward=reward_config(reward), learner=learner_config(learner or {})
    )
    result = P.plan(model, ds, grid, task_file, c)
    prep = prepare_tasks(model, ds, grid, task_file, c)
    keys = (
        "name",
        "success_rate",
        "return_ratio",
        "path_variance_quantile",
        "max_pose_step",
        "path_length",
        "converged_episode",
        "diverged_fraction",
    )
    rows = [{k: r[k] for k in keys} for r in result.summary()["tasks"]]
    conv = np.asarray(result.batch.converged_return_episode).reshape(len(rows), -1)
    for t, (row, o) in enumerate(zip(rows, _optimum_paths(prep, grid, step))):
        row["optimum_path"] = o
        # the goal: >= 95 % of seeds settled by episode 100
        row["converged_by_100"] = float(np.mean(conv[t] <= 100))
        row["converged_p95"] = float(np.quantile(conv[t], 0.95))
    print(label, P.summary_table({"tasks": result.summary()["tasks"]}), sep="\n")
    return {"label": label, "reward": reward, "learner": learner or {}, "tasks": rows}


def _figure(results, path: Path) -> None:
    fig, axes = plt.subplots(1, 4, figsize=(18, 4))
    labels = [r["label"] for r in results]
    names = [t["name"] for t in results[0]["tasks"]]
    for ax, key, title in zip(
        axes,
        ("success_rate", "return_ratio", "path_variance_quantile", "path_length"),
        (
            "success rate",
            "best return / optimum",
            "path variance quantile (≤ 0.95: confident)",
            "moves",
        ),
    ):
        for j, name in enumerate(names):
            vals = [np.nan if r["tasks"][j][key] is None else r["tasks"][j][key] for r in results]
            ax.plot(range(len(labels)), vals, "o-", label=f"({name})")
        ax.set_xticks(range(len(labels)), labels, rotation=30)
        ax.set_title(title)
    axes[2].axhline(0.95, color="k", lw=0.8, ls="--")
    axes[0].legend()
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def main() -> None:
    args = parser(__doc__.splitlines()[0]).parse_args()
    cfg = plan_config(args)
    if cfg.fit_iters is None:
        cfg = dataclasses.replace(cfg, fit_iters=FIT_ITERS)
    ds = P.load_dataset(cfg)
    model, _ = P.fit_latent(ds, cfg)
    grid = P.build_grid(model, ds, cfg)
    task_file = P.paper_task_file(seeds=cfg.seeds)
    step = joint_step(motion.fk_numpy(ds.skeleton, ds.Y), np.asarray(ds.seq_starts))
    results = [_one(lab, rew, model, ds, grid, cfg, task_file, step) for lab, rew in SETTINGS]
    learners = [
        _one(lab, {}, model, ds, grid, cfg, task_file, step, learner=ov) for lab, ov in LEARNERS
    ]
    grids = _grids(model, ds, cfg, task_file, step)
    out = Path(args.out)
    _figure(results, out / f"calibrate_{args.data}.png")
    write_json(
        out / f"calibrate_{args.data}.json",
        {
            "data": args.data,
            "fit_iters": cfg.fit_iters,
            "seeds": cfg.seeds,
            "learner": cfg.learner.to_dict(),
            "reward": cfg.reward.to_dict(),
            "settings": results,
            "learners": learners,
            "grids": grids,
        },
    )


if __name__ == "__main__":
    main()
