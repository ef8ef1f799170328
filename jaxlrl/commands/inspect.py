"""``jaxlrl inspect``: skeleton, takes and punches of CMU files or of the embedded dataset."""

from __future__ import annotations

import argparse
import json


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "inspect",
        help="show skeleton, frames and punches of motion data",
        description="Inspect ASF/AMC takes (--asf/--amc) or the embedded dataset (--synthetic, "
        "the default).",
    )
    p.add_argument("--asf", help="ASF skeleton file")
    p.add_argument("--amc", nargs="+", help="AMC take files")
    p.add_argument("--synthetic", action="store_true", help="inspect the embedded punching dataset")
    p.add_argument(
        "--fps", type=float, default=120.0, help="frame rate of the AMC takes (default 120)"
    )
    p.add_argument("--out", help="write the segmentation figure and stick-figure strips here")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from jaxlrl.pipeline.inspect import inspect_motion, inspect_text

    result, skeleton = inspect_motion(
        args.asf, args.amc, fps=args.fps, out=args.out, synthetic=args.synthetic
    )
    print(json.dumps(result) if args.json else inspect_text(result, skeleton))
    return 0
