"""``jaxlrl render``: a run folder (model + policy checkpoints) → figures and animations again."""

from __future__ import annotations

import argparse
import json
import sys


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "render",
        help="redraw the figures, punch animations, exports and report of a finished run",
        description="Restores the latent model and the policy checkpoint of a run folder "
        "(written by `jaxlrl demo` or `jaxlrl plan`) and draws its figures (fig2_3 from "
        "the run's compare/ fits, fig5, fig6, fig7), punch strips and GIFs, the AMC/BVH "
        "exports, summary.json and report.html again into --out (default RUN/render).",
    )
    p.add_argument(
        "run", help="run folder (holds config.json, model/ or a model reference, policy/)"
    )
    p.add_argument("--out", default=None, help="output folder (default RUN/render)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --out")
    p.add_argument("--no-animate", action="store_true", help="skip GIFs and punch strips")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from jaxlrl import pipeline
    from jaxlrl.pipeline.present import summary_table

    result, written = pipeline.render_run(
        args.run, out=args.out, overwrite=args.overwrite, animate=not args.no_animate
    )
    print(summary_table(result.summary()))
    print(json.dumps({"written": written}, indent=1))
    sys.stdout.flush()
    return 0
