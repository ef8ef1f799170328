"""Helpers shared by the run-producing commands (demo, plan, fit, render): flags and the
printed report. Run folders belong to :class:`jaxlrl.pipeline.RunDir`."""

from __future__ import annotations

import json
import sys
from pathlib import Path


def positive(value: int | None, flag: str) -> None:
    """Raises a :class:`~jaxlrl.errors.JaxlrlError` naming ``flag`` unless ``value`` is
    ``None`` or >= 1 (flags that are no :class:`~jaxlrl.pipeline.PlanConfig` field)."""
    from jaxlrl.errors import JaxlrlError

    if value is not None and value < 1:
        raise JaxlrlError(f"expected a positive integer, got {value}", field=flag)


def move_limit(text: str) -> float | None:
    """``--max-move-step``: a number > 0 (frame steps), or ``none`` for no limit (checked by
    :func:`jaxlrl.pipeline.config.check_max_move_step`, the config's own check)."""
    import argparse

    from jaxlrl.errors import JaxlrlError
    from jaxlrl.pipeline.config import check_max_move_step

    if text.strip().lower() in ("none", "off"):
        return None
    try:
        return check_max_move_step(float(text))
    except (ValueError, JaxlrlError):
        raise argparse.ArgumentTypeError(
            f"expected a number of frame steps > 0, or 'none', got {text!r}"
        ) from None


def add_move_limit_flag(p) -> None:
    """``--max-move-step X``: the planner's move limit (``PlanConfig.max_move_step``; not
    given: the config's default)."""
    import argparse

    from jaxlrl.pipeline.config import DEFAULT_MAX_MOVE_STEP, MOVE_LIMIT_KEEP, MOVE_LIMIT_RULES

    p.add_argument(
        "--max-move-step",
        type=move_limit,
        default=argparse.SUPPRESS,
        metavar="X",
        help="largest pose change of one grid move, in the data's median frame steps; longer "
        f"moves are stays (default {DEFAULT_MAX_MOVE_STEP:g}; 'none': no limit)",
    )
    p.add_argument(
        "--move-limit-rule",
        choices=MOVE_LIMIT_RULES,
        default=argparse.SUPPRESS,
        help="'connected' (default): raise the limit where it would leave no piece of the "
        f"confident region with {MOVE_LIMIT_KEEP * 100:.0f}%% of its states (data sampled "
        "densely in time); 'fixed': plan with the limit as given",
    )


#: The flag of each :class:`~jaxlrl.pipeline.PlanConfig` field a command sets.
CONFIG_FLAGS = {
    "seeds": "--seeds",
    "fit_iters": "--fit-iters",
    "data_variations": "--variations",
    "grid_shape": "--grid",
    "confidence_grid": "--confidence-grid",
    "max_move_step": "--max-move-step",
    "move_limit_rule": "--move-limit-rule",
    "learner": "--episodes",
    "episodes": "--episodes",
    "model": "--model",
    "solver": "--solver",
}


def run_config(args, task_file, **options):
    """``(PlanConfig, TaskFile)`` of a run command (:func:`jaxlrl.pipeline.config.plan_config`):
    the stated ``options``, plus ``--max-move-step`` and ``--move-limit-rule`` when given;
    an error in one of them names its flag."""
    from jaxlrl.errors import JaxlrlError
    from jaxlrl.pipeline.config import plan_config

    for key in ("max_move_step", "move_limit_rule"):
        if hasattr(args, key):
            options[key] = getattr(args, key)
    if getattr(args, "episodes", None) is not None:
        options["learner"] = {"episodes": args.episodes}
    try:
        return plan_config(task_file, **options)
    except JaxlrlError as err:
        if err.file is not None:
            raise
        key = (err.field or "").split(".")[0]
        raise JaxlrlError(err.message, field=CONFIG_FLAGS.get(key, err.field)) from None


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
    from jaxlrl.pipeline.present import summary_table

    if as_json:
        print(json.dumps(summary))
    else:
        print(summary_table(summary))
        if note:
            print(note)
        print(f"wall time {summary['wall_s']:.1f} s; wrote {out}")
    sys.stdout.flush()
    return 0
