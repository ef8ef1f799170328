"""Motion pictures: stick-figure strips, punch segmentation, stick-figure GIFs (numpy in)."""

from __future__ import annotations

import os
from collections.abc import Sequence

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

_VIEWS = {"side": (2, 1), "front": (0, 1), "top": (0, 2)}  # (horizontal axis, vertical axis)


def _box_colour(c: str) -> str:
    """A box's colour: the shared style's for ``"target"`` / ``"obstacle"``, else ``c``."""
    from jaxlrl.viz import style

    return {"target": style.TARGET, "obstacle": style.OBSTACLE}.get(c, c)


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
                    (lo[h] + off, lo[v]),
                    hi[h] - lo[h],
                    hi[v] - lo[v],
                    color=_box_colour(col),
                    alpha=0.25,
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
        col = _box_colour(b[2]) if len(b) > 2 else ("tab:green" if k == 0 else "tab:red")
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


def _arm_colour(name: str) -> str:
    """Stick colour of a bone in the shared style (left arm red, right arm blue)."""
    from jaxlrl.viz import style

    c = _colour(name)
    return {"tab:red": style.LEFT_ARM, "tab:blue": style.RIGHT_ARM}.get(c, style.BODY)


def draw_stick(ax, joints, parents, names, h: int, v: int, *, lw: float = 2.0, off=(0.0, 0.0)):
    """One stick figure of ``joints [J, 3]`` projected on axes ``(h, v)`` into ``ax``;
    returns the line artists (one per bone)."""
    P = np.asarray(joints, float)
    return [
        ax.plot(
            [P[p, h] + off[0], P[j, h] + off[0]],
            [P[p, v] + off[1], P[j, v] + off[1]],
            color=_arm_colour(names[j]),
            lw=lw,
            solid_capstyle="round",
        )[0]
        for j, p in enumerate(parents)
        if p >= 0
    ]


def _box_patch(lo, hi, kind: str, h: int, v: int):
    from jaxlrl.viz import style

    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    xy, w, ht = (lo[h], lo[v]), hi[h] - lo[h], hi[v] - lo[v]
    if kind == "target":
        return plt.Rectangle(
            xy, w, ht, fc=style.TARGET, ec=style.TARGET, alpha=0.3, lw=1.5, zorder=1
        )
    return plt.Rectangle(
        xy, w, ht, fill=False, ec=style.OBSTACLE, hatch=style.OBSTACLE_HATCH, lw=1.5, zorder=1.5
    )


_TWO_VIEWS = (("front (x lateral, y up)", 0, 1), ("side (z forward, y up)", 2, 1))


def animate_punch(
    joints,
    parents,
    names,
    path_gif: str | os.PathLike,
    *,
    effector: int,
    boxes: Sequence = (),
    fps: float = 30.0,
    title: str | None = None,
    units: str = "",
) -> str:
    """A two-view (front and side) stick-figure GIF of a punch with the fist's trail.

    The target (green, translucent) and the obstacles (red, hatched, above the target) are
    drawn before the first frame, so every frame, the first included, shows them.

    Args:
      joints: ``[F, J, 3]`` joint positions per frame (x lateral, y up, z forward; the boxes'
        reading).
      parents: ``[J]`` parent per joint (-1 root); names: ``[J]`` joint names.
      path_gif: output file.
      effector: joint index of the fist (its trail is drawn).
      boxes: ``(lo (3,), hi (3,), kind)`` with kind ``"target"`` or ``"obstacle"``.
      fps: the GIF's frame rate (the frames' own).
      title: title prefix.
      units: axis unit label.

    Returns:
      the path written.
    """
    from PIL import Image

    from jaxlrl.viz import style

    X = np.asarray(joints, float)
    fig, axes = plt.subplots(1, 2, figsize=(7.0, 5.2))
    allp = np.concatenate(
        [X.reshape(-1, 3)] + [np.stack([np.asarray(b[0]), np.asarray(b[1])]) for b in boxes]
    )
    lo_, hi_ = allp.min(0) - 2.0, allp.max(0) + 2.0
    arts = []
    for ax, (name, h, v) in zip(axes, _TWO_VIEWS):
        ax.set_xlim(lo_[h], hi_[h])
        ax.set_ylim(lo_[v], hi_[v])
        ax.set_aspect("equal")
        for lo, hi, kind in boxes:
            ax.add_patch(_box_patch(lo, hi, kind, h, v))
        ax.axhline(float(X[:, :, 1].min()), color="0.75", lw=0.8)
        (trail,) = ax.plot([], [], "-", color=style.PATH, lw=1.6, zorder=4)
        (tip,) = ax.plot([], [], "o", color=style.PATH, mec="0.1", ms=5, zorder=5)
        lines = draw_stick(ax, X[0], parents, names, h, v)
        ax.set_title(name, fontsize=9)
        ax.set_xlabel(units, fontsize=7)
        ax.tick_params(labelsize=7)
        arts.append((h, v, lines, trail, tip))
    handles = style.stick_legend_handles()[:1] + [
        plt.Line2D([], [], color=style.PATH, lw=1.6, label="fist trail")
    ]
    handles += style.box_legend_handles(path=False, start=False, obstacle=len(boxes) > 1)
    fig.legend(handles=handles, loc="lower center", ncol=len(handles), fontsize=7, frameon=False)
    label = fig.suptitle(title or "", fontsize=10)
    fig.tight_layout(rect=(0, 0.06, 1, 0.95))
    segs = [(j, p) for j, p in enumerate(parents) if p >= 0]
    moving = [label] + [a for _, _, lines, trail, tip in arts for a in (*lines, trail, tip)]
    for a in moving:  # drawn per frame over a background rendered once (blitting)
        a.set_animated(True)
    canvas = fig.canvas
    canvas.draw()
    background = canvas.copy_from_bbox(fig.bbox)
    images = []
    for f in range(len(X)):
        P = X[f]
        canvas.restore_region(background)
        for h, v, lines, trail, tip in arts:
            for ln, (j, p) in zip(lines, segs):
                ln.set_data([P[p, h], P[j, h]], [P[p, v], P[j, v]])
            trail.set_data(X[: f + 1, effector, h], X[: f + 1, effector, v])
            tip.set_data([P[effector, h]], [P[effector, v]])
        label.set_text(f"{title + '  ' if title else ''}frame {f + 1}/{len(X)} ({fps:g} fps)")
        for a in moving:
            if a.axes is not None:
                a.axes.draw_artist(a)
            else:
                fig.draw_artist(a)
        frame = Image.fromarray(np.asarray(canvas.buffer_rgba())[..., :3].copy())
        if not images:  # one palette for the whole GIF, from its first frame
            palette = frame.quantize(colors=128, method=Image.Quantize.MEDIANCUT)
        images.append(frame.quantize(palette=palette, dither=Image.Dither.NONE))
    plt.close(fig)
    images[0].save(
        str(path_gif),
        save_all=True,
        append_images=images[1:],
        duration=max(20, int(round(1000.0 / fps / 10.0)) * 10),
        loop=0,
        disposal=1,
    )
    return str(path_gif)


def plot_punch_strip(
    joints,
    parents,
    names,
    *,
    n: int = 8,
    hold: int = 0,
    boxes: Sequence = (),
    title: str | None = None,
    units: str = "",
) -> Figure:
    """``n`` evenly spaced frames of a punch (its moving part: ``hold`` frames of guard
    hold at each end left out), side view (z forward), each beside the task's boxes, with
    frame numbers."""
    X = np.asarray(joints, float)
    a, b = hold, max(hold, len(X) - 1 - hold)
    frames = np.unique(np.linspace(a, b, min(n, b - a + 1)).round().astype(int))
    h, v = 2, 1
    span = float(np.ptp(X[..., h]))
    for lo, hi, _ in boxes:
        span = max(span, float(np.max([hi[h], X[..., h].max()]) - np.min([lo[h], X[..., h].min()])))
    spacing = span + 4.0
    fig, ax = plt.subplots(figsize=(max(4.0, 1.9 * len(frames)), 3.8))
    for k, f in enumerate(frames):
        off = k * spacing
        for lo, hi, kind in boxes:
            lo2, hi2 = np.array(lo, float), np.array(hi, float)
            lo2[h] += off
            hi2[h] += off
            ax.add_patch(_box_patch(lo2, hi2, kind, h, v))
        draw_stick(ax, X[f], parents, names, h, v, off=(off, 0.0))
        ax.text(off + X[f, 0, h], X[..., v].min() - 3.0, f"frame {f + 1}", ha="center", fontsize=7)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_ylabel(f"y up ({units})" if units else "y up", fontsize=8)
    if title:
        ax.set_title(title, fontsize=10)
    fig.tight_layout()
    return fig
