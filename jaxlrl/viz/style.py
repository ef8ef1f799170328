"""The one visual language of every jaxlrl figure.

* **Confidence** is drawn with one perceptually uniform colour map, :data:`CONFIDENCE_CMAP`
  (``cividis``), on ``-log10`` of the GP predictive variance, so *light = confident* (the
  paper's convention) everywhere, with the same colour-bar label :data:`CONFIDENCE_LABEL`.
* **Patterns** (high / middle / low punches) have fixed colours (:data:`PATTERN_COLOURS`);
  **hands** a marker: filled for the left hand, open for right-hand punches mirrored onto
  the left (:data:`HAND_MARKERS`).
* **Path, target, obstacle**: the greedy path is orange with a dark edge, the target green
  and translucent, the obstacle red, hatched and outlined and drawn *above* the target (the
  paper's task (a) puts an obstacle inside its target: both stay visible).
* **Stick figures**: the left arm red, the right arm blue, the rest dark grey.

Numpy in, matplotlib artists out; no state.
"""

from __future__ import annotations

import contextlib

import numpy as np
from matplotlib import patheffects
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

__all__ = [
    "CONFIDENCE_CMAP",
    "CONFIDENCE_LABEL",
    "HAND_MARKERS",
    "LEFT_ARM",
    "OBSTACLE",
    "OBSTACLE_HATCH",
    "PATH",
    "PATTERN_COLOURS",
    "RIGHT_ARM",
    "TARGET",
    "BODY",
    "box_legend_handles",
    "confidence",
    "confidence_norm",
    "hand_legend_handles",
    "path_effects",
    "pattern_colour",
    "pattern_phrase",
    "plain_ticks",
    "pattern_legend_handles",
    "stick_legend_handles",
]

#: Perceptually uniform, light at high values: confidence = -log10 variance.
CONFIDENCE_CMAP = "cividis"
#: The colour-bar label of every confidence image.
CONFIDENCE_LABEL = "confidence  −log₁₀ σ²  (light = confident)"
#: Punch pattern → colour (others: grey).
PATTERN_COLOURS = {"high": "#d62728", "middle": "#7b2cbf", "low": "#0f8b8d"}
#: Hand → marker: filled circle for the left hand, open circle for mirrored right-hand punches.
HAND_MARKERS = {"left": ("o", "full"), "right": ("o", "none")}
PATH = "#ff8c00"
TARGET = "#2ca02c"
OBSTACLE = "#d62728"
OBSTACLE_HATCH = "///"
LEFT_ARM = "#d62728"
RIGHT_ARM = "#1f77b4"
BODY = "0.25"


def confidence(variance) -> np.ndarray:
    """``-log10`` of the GP variance (floored at 1e-12): what every confidence image shows."""
    return -np.log10(np.maximum(np.asarray(variance, np.float64), 1e-12))


def confidence_norm(*variances):
    """One :class:`matplotlib.colors.Normalize` over the confidence of all ``variances`` (so
    panels of one figure share the colour scale)."""
    from matplotlib.colors import Normalize

    c = np.concatenate([confidence(v).reshape(-1) for v in variances])
    return Normalize(vmin=float(c.min()), vmax=float(c.max()))


def pattern_colour(name: str) -> str:
    return PATTERN_COLOURS.get(name, "0.5")


def path_effects(width: float = 3.0):
    """A dark edge under a line so it reads on light and dark backgrounds alike."""
    return [patheffects.Stroke(linewidth=width, foreground="0.1"), patheffects.Normal()]


def pattern_legend_handles(names=("high", "middle", "low")) -> list:
    return [Line2D([], [], color=pattern_colour(n), lw=1.5, label=f"{n} punches") for n in names]


def hand_legend_handles(hands=("left", "right")) -> list:
    labels = {"left": "left hand", "right": "right hand, mirrored"}
    return [
        Line2D(
            [],
            [],
            ls="",
            marker=HAND_MARKERS[h][0],
            fillstyle=HAND_MARKERS[h][1],
            color="0.2",
            label=labels[h],
        )
        for h in hands
        if h in HAND_MARKERS
    ]


def box_legend_handles(*, path: bool = True, obstacle: bool = True, start: bool = True) -> list:
    out = []
    if path:
        out.append(
            Line2D([], [], color=PATH, lw=2, marker="o", ms=3, label="greedy path (best learner)")
        )
    if start:
        out.append(Line2D([], [], ls="", marker="s", color="white", mec="0.1", label="start"))
    out.append(Patch(fc=TARGET, ec=TARGET, alpha=0.5, label="target"))
    if obstacle:
        out.append(Patch(fc="none", ec=OBSTACLE, hatch=OBSTACLE_HATCH, lw=1.5, label="obstacle"))
    return out


def stick_legend_handles() -> list:
    return [
        Line2D([], [], color=LEFT_ARM, lw=2, label="left arm (punching)"),
        Line2D([], [], color=RIGHT_ARM, lw=2, label="right arm"),
        Line2D([], [], color=BODY, lw=2, label="body"),
    ]


def plain_ticks(fig):
    """Plain tick labels on every 2-D axes of ``fig``: no offset or scientific notation (a
    steps axis reads 199.99 ... 200.01, not ``1e-11 + 2e2``); returns ``fig``."""
    for ax in fig.axes:
        if getattr(ax, "name", "") == "3d":
            continue
        for axis in ("x", "y"):
            # not a ScalarFormatter (log, categorical axes): left as it is
            with contextlib.suppress(AttributeError):
                ax.ticklabel_format(axis=axis, useOffset=False, style="plain")
    return fig


def pattern_phrase(patterns) -> str:
    """The dataset's patterns in words: ``"its pattern (high)"``, ``"its 2 patterns (high,
    middle)"``, ``"its 3 patterns (high, middle, low)"``, in :data:`PATTERN_COLOURS` order
    then first seen."""
    order = list(PATTERN_COLOURS)
    seen = list(dict.fromkeys(str(p) for p in patterns))
    names = sorted(
        seen, key=lambda n: (order.index(n) if n in order else len(order), seen.index(n))
    )
    if not names:
        return "no patterns"
    if len(names) == 1:
        return f"its pattern ({names[0]})"
    return f"its {len(names)} patterns ({', '.join(names)})"
