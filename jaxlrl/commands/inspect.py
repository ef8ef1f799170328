"""``jaxlrl inspect``: skeleton, takes and punches of CMU files or of the embedded dataset."""

from __future__ import annotations

import argparse
import json

from jaxlrl.commands._common import add_bvh_flags

#: Highest frame rate ``--fps`` accepts (motion capture runs at 60-480 Hz).
MAX_FPS = 10_000.0


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "inspect",
        help="show skeleton, frames and punches of motion data",
        description="Inspect ASF/AMC takes (--asf/--amc), BVH takes (--bvh) or the embedded "
        "dataset (--synthetic, the default).",
    )
    p.add_argument("--asf", help="ASF skeleton file")
    p.add_argument("--amc", nargs="+", help="AMC take files")
    p.add_argument("--bvh", nargs="+", help="BVH take files of one rig (instead of --asf/--amc)")
    add_bvh_flags(p)
    p.add_argument("--synthetic", action="store_true", help="inspect the embedded punching dataset")
    p.add_argument(
        "--fps", type=float, default=120.0, help="frame rate of the AMC takes (default 120)"
    )
    p.add_argument("--out", help="write the segmentation figure and stick-figure strips here")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import math

    from jaxlrl.errors import JaxlrlError
    from jaxlrl.pipeline.inspect import inspect_motion, inspect_text

    if not (math.isfinite(args.fps) and 0 < args.fps <= MAX_FPS):
        raise JaxlrlError(
            f"expected a frame rate in (0, {MAX_FPS:g}], got {args.fps}", field="--fps"
        )

    result, skeleton = inspect_motion(
        args.asf,
        args.amc,
        fps=args.fps,
        out=args.out,
        synthetic=args.synthetic,
        bvh=args.bvh,
        units=args.units,
        effector=args.effector,
        up=args.up,
        facing=args.facing,
    )
    print(json.dumps(result) if args.json else inspect_text(result, skeleton))
    return 0
