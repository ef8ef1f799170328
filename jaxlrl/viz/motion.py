"""Motion pictures: stick-figure strips, punch segmentation, stick-figure GIFs (numpy in)."""

from __future__ import annotations

import os
from collections.abc import Sequence

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

_VIEWS = {"side": (2, 1), "front": (0, 1), "top": (0, 2)}  # (horizontal axis, vertical axis)


def _segments(skeleton):
    return [(j, p) for j, p in enumerate(skeleton.parents) if p >= 0]


def _colour(name: str) -> str:
    if name.startswith("l") and any(
        k in name for k in ("clavicle", "humerus", "radius", "wrist", "hand", "fingers", "thumb")
    ):
        return "tab:red"
    if name.startswith("r") and any(
        k in name for k in ("clavicle", "humerus", "radius", "wrist", "hand", "fingers", "thumb")
    ):
        return "tab:blue"
    return "0.25"


def _positions(skeleton, poses) -> np.ndarray:
    from jaxlrl.motion.fk import fk_numpy

    return fk_numpy(skeleton, np.atleast_2d(np.asarray(poses, dtype=np.float64)))


def plot_stick_figures(
    skeleton,
    poses,
    *,
    n: int = 8,
    frames: Sequence[int] | None = None,
    view: str = "side",
    spacing: float | None = None,
    title: str | None = None,
    ax=None,
    boxes: Sequence = (),
) -> Figure:
    """A strip of stick figures.

    Args:
      skeleton: the skeleton.
      poses: [T, D] poses (body or world frame).
      n: number of evenly spaced frames to draw (ignored if ``frames`` given).
      frames: explicit frame indices.
      view: ``"side"`` (z right, y up; punches go right), ``"front"`` (x, y) or ``"top"``.
      spacing: horizontal offset between figures (data units); default from the motion.
      title: figure title.
      ax: draw into this axes.
      boxes: AABBs ``(lo (3,), hi (3,), colour)`` drawn behind every figure.

    Returns:
      the matplotlib Figure.
    """
    poses = np.atleast_2d(np.asarray(poses, dtype=np.float64))
    T = len(poses)
    if frames is None:
        frames = np.unique(np.linspace(0, T - 1, min(n, T)).round().astype(int))
    X = _positions(skeleton, poses[np.asarray(frames)])
    h, v = _VIEWS[view]
    if spacing is None:
        spacing = float(np.ptp(X[..., h]) + 6.0)
    if ax is None:
        fig, ax = plt.subplots(figsize=(max(4.0, 1.6 * len(frames)), 3.6))
    else:
        fig = ax.figure
    names = skeleton.joint_names
    for k, (f, P) in enumerate(zip(frames, X)):
        off = k * spacing - P[0, h]
        for lo, hi, col in boxes:
            lo, hi = np.asarray(lo), np.asarray(hi)
            ax.add_patch(
                plt.Rectangle(
                    (lo[h] + off, lo[v]), hi[h] - lo[h], hi[v] - lo[v], color=col, alpha=0.25
                )
            )
        for j, p in _segments(skeleton):
            ax.plot(
                [P[p, h] + off, P[j, h] + off], [P[p, v], P[j, v]], color=_colour(names[j]), lw=2
            )
        ax.text(off + P[0, h], np.min(X[..., v]) - 2.0, str(int(f)), ha="center", fontsize=8)
    ax.axhline(0.0, color="0.7", lw=0.8)
    ax.set_aspect("equal")
    ax.set_xticks([])
    if title:
        ax.set_title(title)
    fig.tight_layout()
    return fig


def plot_segmentation(
    signals: dict, punches: Sequence, *, fps: float = 120.0, title: str | None = None
) -> Figure:
    """Fist height and extension over time with the punch cuts.

    Args:
      signals: :func:`jaxlrl.motion.segment.punch_signals` output for the take.
      punches: :class:`jaxlrl.motion.segment.Punch` list for the take.
      fps: frame rate (x axis in seconds).
      title: figure title.
    """
    fig, axes = plt.subplots(2, 1, figsize=(14, 5.5), sharex=True)
    colours = {"left": "tab:red", "right": "tab:blue"}
    N = len(signals["root_y"])
    t = np.arange(N) / fps
    for side in ("left", "right"):
        axes[0].plot(
            t, signals[side]["fist_y"], color=colours[side], lw=0.9, label=f"{side} fist height"
        )
        axes[1].plot(
            t, signals[side]["ext"], color=colours[side], lw=0.9, label=f"{side} extension"
        )
    axes[0].plot(t, signals["root_y"], color="0.4", lw=0.8, label="root height")
    marks = {"high": "^", "middle": "o", "low": "v"}
    for p in punches:
        c = colours[p.hand]
        for ax in axes:
            ax.axvspan(p.start / fps, p.end / fps, color=c, alpha=0.12)
            ax.axvline(p.start / fps, color=c, lw=0.6, ls="--")
            ax.axvline(p.end / fps, color=c, lw=0.6, ls=":")
        if p.peak >= 0:
            axes[0].plot(
                p.peak / fps, signals[p.hand]["fist_y"][p.peak], marks[p.height], color=c, ms=7
            )
    axes[0].set_ylabel("height (data units)")
    axes[1].set_ylabel("|fist − shoulder| / arm")
    axes[1].set_xlabel("time (s)")
    axes[0].legend(loc="upper right", fontsize=7, ncol=3)
    from jaxlrl.motion.segment import count_punches

    cnt = count_punches(punches)
    summary = "; ".join(f"{h}: " + ", ".join(f"{k} {v}" for k, v in cnt[h].items()) for h in cnt)
    axes[0].set_title((title + " — " if title else "") + summary + "  (▲ high, ● middle, ▼ low)")
    fig.tight_layout()
    return fig


def animate_stick(
    skeleton,
    poses,
    path_gif: str | os.PathLike,
    *,
    boxes: Sequence = (),
    fps: float = 30.0,
    view: str = "side",
    title: str | None = None,
) -> str:
    """Write a stick-figure GIF (matplotlib ``PillowWriter``).

    Args:
      skeleton: the skeleton.
      poses: [T, D] poses.
      path_gif: output file.
      boxes: AABBs as ``(lo (3,), hi (3,))`` or ``(lo, hi, colour)``; the first is the target
        (green) and the rest obstacles (red) unless a colour is given.
      fps: frame rate of the GIF.
      view: ``"side"``, ``"front"`` or ``"top"``.
      title: title.

    Returns:
      the path written.
    """
    from matplotlib.animation import FuncAnimation, PillowWriter

    X = _positions(skeleton, poses)
    h, v = _VIEWS[view]
    items = []
    for k, b in enumerate(boxes):
        col = b[2] if len(b) > 2 else ("tab:green" if k == 0 else "tab:red")
        items.append((np.asarray(b[0]), np.asarray(b[1]), col))
    fig, ax = plt.subplots(figsize=(4.5, 4.5))
    pts = [X[..., [h, v]].reshape(-1, 2)] + [
        np.array([[lo[h], lo[v]], [hi[h], hi[v]]]) for lo, hi, _ in items
    ]
    allp = np.concatenate(pts)
    lo_, hi_ = allp.min(0) - 2.0, allp.max(0) + 2.0
    ax.set_xlim(lo_[0], hi_[0])
    ax.set_ylim(min(lo_[1], -0.5), hi_[1])
    ax.set_aspect("equal")
    for lo, hi, col in items:
        ax.add_patch(
            plt.Rectangle((lo[h], lo[v]), hi[h] - lo[h], hi[v] - lo[v], color=col, alpha=0.3)
        )
    ax.axhline(0.0, color="0.7", lw=0.8)
    names = skeleton.joint_names
    segs = _segments(skeleton)
    lines = [ax.plot([], [], color=_colour(names[j]), lw=2)[0] for j, _ in segs]
    label = ax.set_title(title or "")

    def draw(f):
        P = X[f]
        for ln, (j, p) in zip(lines, segs):
            ln.set_data([P[p, h], P[j, h]], [P[p, v], P[j, v]])
        label.set_text(f"{title + '  ' if title else ''}frame {f}")
        return lines

    anim = FuncAnimation(fig, draw, frames=len(X), blit=False)
    anim.save(str(path_gif), writer=PillowWriter(fps=max(1, int(round(fps)))))
    plt.close(fig)
    return str(path_gif)
