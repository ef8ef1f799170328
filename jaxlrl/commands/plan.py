"""``jaxlrl plan``: a latent-model checkpoint (or the task file's ``[data]``, fitted first) +
a task file → policies, figures, exports.

Precedence, as :func:`jaxlrl.pipeline.config.plan_config` states it: a flag > the task file
> the defaults. The data is the checkpoint's (``--model``) or the task file's ``[data]``
table (fitted with ``--fit-iters``), never both."""

from __future__ import annotations

import argparse

from jaxlrl.commands._common import add_move_limit_flag, add_run_flags, report, run_config
from jaxlrl.pipeline.config import DEFAULT_GRID_SHAPE, DEFAULT_SEEDS


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "plan",
        help="plan punches for the tasks of a file on a fitted latent model",
        description="Loads a latent model (the --out folder of `jaxlrl fit`, or a run folder) "
        "or fits one on the data the task file's [data] table names, runs tasks x seeds "
        "learners in one batch, writes the policy checkpoint, figures, punch animations, "
        "AMC/BVH exports and summary.json to --out.",
    )
    p.add_argument(
        "--model",
        default=None,
        help="folder written by `jaxlrl fit` (or its model/); without it the task file's "
        "[data] table names the data, and a model is fitted on it first",
    )
    p.add_argument(
        "--fit-iters",
        type=int,
        default=None,
        help="without --model: the fit's iteration cap (default: the fitter's, ending on its "
        "convergence test)",
    )
    p.add_argument("--tasks", required=True, help="task file (.toml or .json)")
    p.add_argument(
        "--seeds",
        type=int,
        default=None,
        help=f"learners per task (default: the task file's `seeds`, else {DEFAULT_SEEDS})",
    )
    p.add_argument(
        "--episodes",
        type=int,
        default=None,
        help="a fixed budget of this many episodes per learner (the paper's 200; default: "
        "adaptive, learning until 95%% of each task's learners have settled, at most 1000)",
    )
    _add_grid_flags(p)
    add_move_limit_flag(p)
    p.add_argument(
        "--solver",
        choices=("sarsa", "dp"),
        default="sarsa",
        help="sarsa: the batched SARSA(lambda) learners (default); dp: value iteration on the "
        "same rewards, the exact optimum in one jit (instant plans, no learning curves)",
    )
    p.add_argument("--out", required=True, help="run folder (must not exist or be empty)")
    add_run_flags(p, "plan")
    p.set_defaults(func=run)


def _add_grid_flags(p: argparse.ArgumentParser) -> None:
    """``--grid`` and ``--confidence-grid``."""
    p.add_argument(
        "--grid",
        type=int,
        nargs=2,
        default=None,
        metavar=("NX", "NY"),
        help="latent grid size (default {} {})".format(*DEFAULT_GRID_SHAPE),
    )
    p.add_argument(
        "--confidence-grid",
        type=int,
        nargs=2,
        default=None,
        metavar=("NX", "NY"),
        help="measure the confidence reference on a grid of this size over the same box, "
        "whatever --grid plans on (default: on the planning grid itself; e.g. {} {} keeps "
        "the default grid's confident region on a finer grid)".format(*DEFAULT_GRID_SHAPE),
    )


def run(args: argparse.Namespace) -> int:
    from jaxlrl import pipeline

    task_file = pipeline.load_task_file(args.tasks)  # validate before touching the output folder
    options = {"seeds": args.seeds, "solver": args.solver}
    if args.grid is not None:
        options["grid_shape"] = tuple(args.grid)
    if args.confidence_grid is not None:
        options["confidence_grid"] = tuple(args.confidence_grid)
    if args.fit_iters is not None:
        options["fit_iters"] = args.fit_iters
    cfg, task_file = run_config(args, task_file, **options)
    log = (lambda *a: None) if args.json else (lambda *a: print(*a, flush=True))
    run_dir, summary = pipeline.plan_run(
        args.model,
        task_file,
        cfg,
        out=args.out,
        resume=args.resume,
        overwrite=args.overwrite,
        progress=not args.json,
        animate=not args.no_animate,
        log=log,
    )
    return report(run_dir.path, summary, as_json=args.json)
