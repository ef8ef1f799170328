"""Helpers shared by the run-producing commands (demo, plan, fit, render): flags and the
printed report. Run folders belong to :class:`jaxlrl.pipeline.RunDir`."""

from __future__ import annotations

import json
import sys
from pathlib import Path


def positive(value: int | None, flag: str) -> None:
    """Raises a :class:`~jaxlrl.errors.JaxlrlError` naming ``flag`` unless ``value`` is
    ``None`` or >= 1."""
    from jaxlrl.errors import JaxlrlError

    if value is not None and value < 1:
        raise JaxlrlError(f"expected a positive integer, got {value}", field=flag)


def move_limit(text: str) -> float | None:
    """``--max-move-step``: a number > 0 (frame steps), or ``none`` for no limit."""
    import argparse
    import math

    if text.strip().lower() in ("none", "off"):
        return None
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(
            f"expected a number of frame steps > 0, or 'none', got {text!r}"
        )
    return value


def add_move_limit_flag(p) -> None:
    """``--max-move-step X``: the planner's move limit (``PlanConfig.max_move_step``)."""
    from jaxlrl.pipeline.config import DEFAULT_MAX_MOVE_STEP

    p.add_argument(
        "--max-move-step",
        type=move_limit,
        default=DEFAULT_MAX_MOVE_STEP,
        metavar="X",
        help="largest pose change of one grid move, in the data's median frame steps; longer "
        f"moves are stays (default {DEFAULT_MAX_MOVE_STEP:g}; 'none': no limit)",
    )


#: Axis names ``--up`` and ``--facing`` accept.
AXES = ("+x", "-x", "+y", "-y", "+z", "-z")


def add_bvh_flags(p) -> None:
    """``--effector``, ``--units``, ``--up`` and ``--facing`` of a command reading BVH rigs."""
    p.add_argument(
        "--effector",
        metavar="JOINT",
        help="BVH: the left fist, any joint or an End Site as JOINT@end (default: the hand's "
        "end, e.g. LeftHand's End Site, found by name: LeftHand, mixamorig:LeftHand, hand_l)",
    )
    p.add_argument(
        "--units",
        choices=("cm", "m", "inch"),
        help="BVH length unit (default: inferred from the standing height, and printed)",
    )
    p.add_argument(
        "--up", choices=AXES, help="BVH rest pose's up axis (default: detected, root to shoulders)"
    )
    p.add_argument(
        "--facing",
        choices=AXES,
        help="BVH rest pose's facing axis, e.g. --facing=-y (default: shoulder line x up)",
    )


def add_run_flags(p, what: str, *, animate: bool = True) -> None:
    """``--resume``, ``--overwrite``, ``--json`` (and ``--no-animate``) of a run command."""
    p.add_argument("--resume", action="store_true", help=f"continue an interrupted {what} in --out")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --out")
    if animate:
        p.add_argument("--no-animate", action="store_true", help="skip GIFs and punch strips")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")


def report(out: Path, summary: dict, *, as_json: bool, note: str | None = None) -> int:
    """Prints the summary table (or the summary as JSON) of a run written to ``out``."""
    from jaxlrl.pipeline import summary_table

    if as_json:
        print(json.dumps(summary))
    else:
        print(summary_table(summary))
        if note:
            print(note)
        print(f"wall time {summary['wall_s']:.1f} s; wrote {out}")
    sys.stdout.flush()
    return 0
