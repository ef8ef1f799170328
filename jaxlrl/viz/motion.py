"""Motion pictures: stick-figure strips, punch segmentation, stick-figure GIFs (numpy in)."""

from __future__ import annotations

import os
from collections.abc import Sequence

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.figure import Figure

from jaxlrl.errors import JaxlrlError
from jaxlrl.motion.fk import fk_numpy
from jaxlrl.motion.rig import EFFECTOR_ALIASES, effector_index
from jaxlrl.motion.segment import count_punches
from jaxlrl.motion.skeleton import mirror_name
from jaxlrl.viz import style

_VIEWS = {"side": (2, 1), "front": (0, 1), "top": (0, 2)}  # (horizontal axis, vertical axis)


def _box_colour(c: str) -> str:
    """A box's colour: the shared style's for ``"target"`` / ``"obstacle"``, else ``c``."""
    return {"target": style.TARGET, "obstacle": style.OBSTACLE}.get(c, c)


def _segments(skeleton):
    return [(j, p) for j, p in enumerate(skeleton.parents) if p >= 0]


def _bare(name: str) -> str:
    return name.rpartition(":")[2].split("@")[0].lower()


def _hand(names, side: str) -> int | None:
    """The first joint named as a ``side`` hand (:data:`~jaxlrl.motion.rig.EFFECTOR_ALIASES`,
    ignoring case and a namespace), or ``None``."""
    bare = [_bare(n) if "@" not in n else "" for n in names]
    for alias in EFFECTOR_ALIASES[side]:
        a = _bare(alias)
        if a in bare:
            return bare.index(a)
    return None


def limb_sides(parents, names, *, effector: int | None = None) -> list[str]:
    """``"left"``, ``"right"`` or ``""`` per joint: the whole limb (below the joint where the
    two hands' chains meet) that carries each hand, found from the tree on any rig.

    Args:
      parents: ``[J]`` parent per joint (-1 root).
      names: ``[J]`` joint names (the hands are found by name when not given).
      effector: the left fist's joint (the limb drawn as the left arm); ``None``: by name.
    """
    parents = [int(p) for p in parents]
    hands = {"left": _hand(names, "left") if effector is None else int(effector)}
    hands["right"] = _hand(names, "right")
    if hands["left"] is not None and hands["right"] is None:
        other = mirror_name(names[hands["left"]], names)
        hands["right"] = names.index(other) if other != names[hands["left"]] else None

    def up(j):
        out = [j]
        while parents[out[-1]] >= 0:
            out.append(parents[out[-1]])
        return out

    sides = [""] * len(parents)
    if hands["left"] is None or hands["right"] is None or hands["left"] == hands["right"]:
        return sides
    chains = {s: up(j) for s, j in hands.items()}
    for side, mine in chains.items():
        theirs = set(chains["right" if side == "left" else "left"])
        k = next((i for i, j in enumerate(mine) if j in theirs), len(mine))
        if k == 0:
            continue
        top = mine[k - 1]  # the limb's first joint below the meeting point
        for j in range(len(parents)):
            if top in up(j):
                sides[j] = side
    return sides


def limb_colours(parents, names, *, effector: int | None = None) -> list[str]:
    """Stick colour per joint's bone: left arm :data:`~jaxlrl.viz.style.LEFT_ARM`, right arm
    :data:`~jaxlrl.viz.style.RIGHT_ARM`, the rest :data:`~jaxlrl.viz.style.BODY`
    (:func:`limb_sides`)."""
    table = {"left": style.LEFT_ARM, "right": style.RIGHT_ARM, "": style.BODY}
    return [table[s] for s in limb_sides(parents, names, effector=effector)]


def _positions(skeleton, poses) -> np.ndarray:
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
    try:
        left = effector_index(skeleton, "left_fist")
    except JaxlrlError:  # no fist on this rig: the arms are found by name, or not coloured
        left = None
    colours = limb_colours(skeleton.parents, skeleton.joint_names, effector=left)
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
            ax.plot([P[p, h] + off, P[j, h] + off], [P[p, v], P[j, v]], color=colours[j], lw=2)
        ax.text(off + P[0, h], np.min(X[..., v]) - 2.0, str(int(f)), ha="center", fontsize=8)
    ax.axhline(0.0, color="0.7", lw=0.8)
    ax.set_aspect("equal")
    ax.set_xticks([])
    if title:
        ax.set_title(title)
    fig.tight_layout()
    return fig


#: Short marks of the segmenter's rejection reasons (:func:`~jaxlrl.motion.segment_report`).
REJECT_CODES = {
    "extension < ext_threshold": "E",
    "forward reach < fwd_threshold": "F",
    "plateau (same peak)": "P",
    "rise from guard < prominence": "R",
    "cut at the take's edge": "C",
}


def _rejected(ax, signals, candidates, fps: float, colours: dict, cfg) -> None:
    """Each rejected peak on the extension panel: an x and the code of its reason, with the
    forward reach drawn dotted and both thresholds, and a legend of the codes."""
    t = np.arange(len(signals["root_y"])) / fps
    for side in ("left", "right"):
        ax.plot(t, signals[side]["fwd"], color=colours[side], lw=0.6, ls=":", label=f"{side} fwd")
    if cfg is not None:
        ax.axhline(cfg.ext_threshold, color="0.3", lw=0.7, ls="--", label="ext threshold")
        ax.axhline(cfg.fwd_threshold, color="0.3", lw=0.7, ls=":", label="fwd threshold")
    used = set()
    for c in candidates:
        if c.accepted:
            continue
        code = REJECT_CODES.get(c.reason, "?")
        used.add((code, c.reason))
        ax.plot(c.peak / fps, c.ext, "x", color=colours[c.hand], ms=6, mew=1.4)
        ax.annotate(
            code,
            (c.peak / fps, c.ext),
            xytext=(0, 5),
            textcoords="offset points",
            ha="center",
            fontsize=7,
            color=colours[c.hand],
        )
    if used:
        text = "rejected peaks (x): " + "; ".join(f"{k} {r}" for k, r in sorted(used))
        ax.text(0.0, -0.32, text, transform=ax.transAxes, fontsize=7, va="top")


def plot_segmentation(
    signals: dict,
    punches: Sequence,
    *,
    fps: float = 120.0,
    title: str | None = None,
    candidates: Sequence = (),
    cfg=None,
) -> Figure:
    """Fist height and extension over time with the punch cuts, and why every rejected
    peak was rejected.

    Args:
      signals: :func:`jaxlrl.motion.segment.punch_signals` output for the take.
      punches: :class:`jaxlrl.motion.segment.Punch` list for the take.
      fps: frame rate (x axis in seconds).
      title: figure title.
      candidates: the :class:`~jaxlrl.motion.segment.Candidate` peaks of
        :func:`~jaxlrl.motion.segment_report`; each rejected one is marked with the code of
        its reason (:data:`REJECT_CODES`).
      cfg: the :class:`~jaxlrl.motion.SegmentConfig` used (its thresholds are drawn).
    """
    fig, axes = plt.subplots(2, 1, figsize=(14, 6.0), sharex=True)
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
    _rejected(axes[1], signals, candidates, fps, colours, cfg)
    axes[0].set_ylabel("height (data units)")
    axes[1].set_ylabel("reach / arm length")
    axes[1].set_xlabel("time (s)")
    axes[0].legend(loc="upper right", fontsize=7, ncol=3)
    axes[1].legend(loc="upper right", fontsize=7, ncol=4)
    cnt = count_punches(punches)
    summary = "; ".join(f"{h}: " + ", ".join(f"{k} {v}" for k, v in cnt[h].items()) for h in cnt)
    axes[0].set_title((title + " — " if title else "") + summary + "  (▲ high, ● middle, ▼ low)")
    fig.tight_layout()
    return fig


def draw_stick(
    ax,
    joints,
    parents,
    names,
    h: int,
    v: int,
    *,
    lw: float = 2.0,
    off=(0.0, 0.0),
    effector: int | None = None,
):
    """One stick figure of ``joints [J, 3]`` projected on axes ``(h, v)`` into ``ax``, the
    arms coloured on any rig (:func:`limb_colours`); returns the line artists (one per
    bone)."""
    P = np.asarray(joints, float)
    colours = limb_colours(parents, names, effector=effector)
    return [
        ax.plot(
            [P[p, h] + off[0], P[j, h] + off[0]],
            [P[p, v] + off[1], P[j, v] + off[1]],
            color=colours[j],
            lw=lw,
            solid_capstyle="round",
        )[0]
        for j, p in enumerate(parents)
        if p >= 0
    ]


def _box_patch(lo, hi, kind: str, h: int, v: int):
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
    X = np.asarray(joints, float)
    fig, axes = plt.subplots(1, 2, figsize=(7.0, 5.2))
    arts = _punch_views(axes, X, parents, names, effector=effector, boxes=boxes, units=units)
    handles = style.stick_legend_handles()[:1] + [
        plt.Line2D([], [], color=style.PATH, lw=1.6, label="fist trail")
    ]
    handles += style.box_legend_handles(path=False, start=False, obstacle=len(boxes) > 1)
    fig.legend(handles=handles, loc="lower center", ncol=len(handles), fontsize=7, frameon=False)
    label = fig.suptitle(title or "", fontsize=10)
    fig.tight_layout(rect=(0, 0.06, 1, 0.95))
    segs = [(j, p) for j, p in enumerate(parents) if p >= 0]

    def update(f: int) -> None:
        P = X[f]
        for h, v, lines, trail, tip in arts:
            for ln, (j, p) in zip(lines, segs):
                ln.set_data([P[p, h], P[j, h]], [P[p, v], P[j, v]])
            trail.set_data(X[: f + 1, effector, h], X[: f + 1, effector, v])
            tip.set_data([P[effector, h]], [P[effector, v]])
        label.set_text(f"{title + '  ' if title else ''}frame {f + 1}/{len(X)} ({fps:g} fps)")

    moving = [label] + [a for _, _, lines, trail, tip in arts for a in (*lines, trail, tip)]
    images = _blit_frames(fig, moving, update, len(X))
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


def _punch_views(axes, X, parents, names, *, effector: int, boxes, units: str) -> list:
    """The front and side views of :func:`animate_punch` at its first frame: limits over
    every frame and box, the boxes, the ground line; returns per view ``(h, v, bone lines,
    trail, tip)``, the artists each frame moves."""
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
        lines = draw_stick(ax, X[0], parents, names, h, v, effector=effector)
        ax.set_title(name, fontsize=9)
        ax.set_xlabel(units, fontsize=7)
        ax.tick_params(labelsize=7)
        arts.append((h, v, lines, trail, tip))
    return arts


def _blit_frames(fig, moving: Sequence, update, n: int) -> list:
    """``n`` GIF frames of ``fig`` by blitting: everything but the ``moving`` artists is
    rendered once as the background; per frame ``update(f)`` moves them and only they are
    drawn over it. Frames share one 128-colour palette, from the first frame."""
    from PIL import Image

    for a in moving:
        a.set_animated(True)
    canvas = fig.canvas
    canvas.draw()
    background = canvas.copy_from_bbox(fig.bbox)
    images = []
    for f in range(n):
        canvas.restore_region(background)
        update(f)
        for a in moving:
            if a.axes is not None:
                a.axes.draw_artist(a)
            else:
                fig.draw_artist(a)
        frame = Image.fromarray(np.asarray(canvas.buffer_rgba())[..., :3].copy())
        if not images:  # one palette for the whole GIF, from its first frame
            palette = frame.quantize(colors=128, method=Image.Quantize.MEDIANCUT)
        images.append(frame.quantize(palette=palette, dither=Image.Dither.NONE))
    return images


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
