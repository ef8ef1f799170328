"""``jaxlrl demo``: the README's main job on the embedded dataset.

Embedded punching dataset → GPDM fit → 60×48 latent grid (moves of at most two frame steps)
→ the paper's four Figure-7 tasks × 32 seeds in one batched call → figures, punch GIFs,
AMC/BVH exports, checkpoints and ``summary.json`` in ``checkpoints/demo-<time>/`` (or ``--out``).
"""

from __future__ import annotations

import argparse

from jaxlrl.commands._common import (
    add_move_limit_flag,
    add_run_flags,
    report,
    run_config,
)
from jaxlrl.pipeline.config import (
    DEFAULT_GRID_SHAPE,
    DEFAULT_MODEL,
    DEFAULT_SEEDS,
    DEMO_FIT_ITERS,
    MODELS,
    PAPER_READING_NOTE,
    PlanConfig,
)


def add_parser(subparsers) -> None:
    data_variations = PlanConfig.__dataclass_fields__["data_variations"].default
    p = subparsers.add_parser(
        "demo",
        help="the main job: fit a GPDM on the embedded data and plan the paper's punches",
        description=__doc__.split("\n\n")[1] if __doc__ else None,
    )
    p.add_argument("--out", default=None, help="run folder (default checkpoints/demo-<time>)")
    p.add_argument(
        "--seeds",
        type=int,
        default=DEFAULT_SEEDS,
        help=f"learners per task (default {DEFAULT_SEEDS})",
    )
    p.add_argument("--episodes", type=int, default=None, help="episodes per learner")
    p.add_argument(
        "--fit-iters",
        type=int,
        default=DEMO_FIT_ITERS,
        help=f"GPDM optimiser iterations (default {DEMO_FIT_ITERS})",
    )
    p.add_argument("--model", choices=MODELS, default=DEFAULT_MODEL)
    p.add_argument("--grid", type=int, nargs=2, default=DEFAULT_GRID_SHAPE, metavar=("NX", "NY"))
    add_move_limit_flag(p)
    p.add_argument("--variations", type=int, default=data_variations, help="sequences per pattern")
    add_run_flags(p, "demo")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from jaxlrl import pipeline
    from jaxlrl.compile_cache import enable_compile_cache

    enable_compile_cache()  # compiled programs persist across runs (jaxlrl/compile_cache.py)

    cfg, task_file = run_config(
        args,
        pipeline.demo_task_file(seeds=None),
        model=args.model,
        fit_iters=args.fit_iters,
        seeds=args.seeds,
        grid_shape=tuple(args.grid),
        data_variations=args.variations,
    )
    log = (lambda *a: None) if args.json else (lambda *a: print(*a, flush=True))
    run_dir, summary = pipeline.demo_run(
        cfg,
        task_file,
        out=args.out,
        resume=args.resume,
        overwrite=args.overwrite,
        progress=not args.json,
        animate=not args.no_animate,
        log=log,
    )
    return report(run_dir.path, summary, as_json=args.json, note=PAPER_READING_NOTE)
