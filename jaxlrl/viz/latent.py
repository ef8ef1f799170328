"""Latent-map figures (numpy in, matplotlib Figure out).

Shape legend: ``N`` frames, ``P`` sequences, ``S`` grid states.
"""

from __future__ import annotations

import numpy as np

from jaxlrl.viz import style

__all__ = [
    "PATTERN_ORDER",
    "draw_confidence",
    "sequence_labels",
    "draw_latent_map",
    "pattern_groups",
    "plot_latent_map",
    "plot_latent_maps",
]

#: Colour order of the punch patterns in latent maps (others follow).
PATTERN_ORDER = ("high", "middle", "low")


def pattern_groups(dataset) -> np.ndarray:
    """Colour group of every sequence of ``dataset`` by its ``pattern`` label, high/middle/low
    first (the same colours in every latent map)."""
    pats = [str(lab.get("pattern", "?")) for lab in dataset.labels]
    names = sorted(
        set(pats),
        key=lambda n: (PATTERN_ORDER.index(n) if n in PATTERN_ORDER else len(PATTERN_ORDER), n),
    )
    return np.array([names.index(p) for p in pats])


def sequence_labels(dataset, key: str, default: str = "?") -> list[str]:
    """``dataset.labels[p][key]`` of every sequence (e.g. ``"pattern"``). For ``"hand"``, a
    punch mirrored onto the left hand counts as ``"right"`` (the hand that threw it), so
    maps tell captured left-hand punches from mirrored right-hand ones."""
    out = []
    for lab in dataset.labels:
        v = str(lab.get(key, default))
        if key == "hand" and lab.get("mirrored"):
            v = "right"
        out.append(v)
    return out


def draw_confidence(ax, var_grid, *, norm=None, colorbar: bool = True, zorder: float = 0):
    """The confidence image of ``var_grid = (gx [nx], gy [ny], var [S])`` (``s = ix * ny +
    iy``) into ``ax``: smooth (bicubic) over the grid's extent, light = confident, with the
    shared colour bar. Returns the image."""
    gx, gy, var = (np.asarray(a, np.float64) for a in var_grid)
    img = style.confidence(var).reshape(len(gx), len(gy)).T
    im = ax.imshow(
        img,
        origin="lower",
        extent=(gx[0], gx[-1], gy[0], gy[-1]),
        aspect="auto",
        cmap=style.CONFIDENCE_CMAP,
        norm=norm,
        interpolation="bicubic",
        zorder=zorder,
    )
    if colorbar:
        ax.figure.colorbar(im, ax=ax, label=style.CONFIDENCE_LABEL, fraction=0.046, pad=0.03)
    return im


def _draw_sequence(ax, xs, ys, colour, marker, fill) -> None:
    """One sequence's latent line, its frames as markers and an arrow-head at its end."""
    ax.plot(xs, ys, "-", lw=0.9, color=colour, alpha=0.9, zorder=2)
    ax.plot(xs, ys, ls="", marker=marker, fillstyle=fill, ms=2.6, mew=0.6, color=colour, zorder=3)
    if len(xs) > 1:
        ax.annotate(
            "",
            xy=(xs[-1], ys[-1]),
            xytext=(xs[-2], ys[-2]),
            arrowprops={"arrowstyle": "-|>", "color": colour, "lw": 0.8},
            zorder=3,
        )


def _pattern_legend(ax, patterns, hands) -> None:
    """The legend of the patterns (and hands) present."""
    present = [p for p in PATTERN_ORDER if p in set(patterns)]
    handles = style.pattern_legend_handles(present)
    if hands is not None:
        handles += style.hand_legend_handles([h for h in ("left", "right") if h in hands])
    ax.legend(handles=handles, loc="best", fontsize=7, framealpha=0.85)


def draw_latent_map(
    ax,
    x,
    seq_starts,
    groups=None,
    var_grid=None,
    title=None,
    *,
    patterns=None,
    hands=None,
    norm=None,
    colorbar: bool = True,
    legend: bool = True,
) -> None:
    """Draws latent trajectories over an optional confidence image into ``ax``.

    Each sequence is a line in temporal order (its frames as markers, an arrow-head at its
    last frame), coloured by its pattern; filled markers are left-hand punches, open ones
    right-hand punches mirrored onto the left.

    Args:
      ax: the axes.
      x: ``[N, Q]`` latents (the first two dims are drawn).
      seq_starts: ``[P]`` first frame of each sequence.
      groups: ``[P]`` integer group per sequence (colours when ``patterns`` is not given).
      var_grid: ``(gx [nx], gy [ny], var [S])`` for the confidence image.
      title: axes title.
      patterns: ``[P]`` pattern name per sequence (``high``/``middle``/``low``).
      hands: ``[P]`` hand per sequence (``left``/``right``).
      norm: shared confidence normalisation.
      colorbar: draw the confidence colour bar.
      legend: draw the pattern/hand legend.
    """
    import matplotlib

    x = np.asarray(x)
    n = x.shape[0]
    starts = np.asarray(seq_starts, dtype=np.int64)
    ends = np.append(starts[1:], n)
    if var_grid is not None:
        draw_confidence(ax, var_grid, norm=norm, colorbar=colorbar)
    cmap = matplotlib.colormaps["tab10"]
    y2 = x[:, 1] if x.shape[1] > 1 else np.zeros(n)
    for p, (s, e) in enumerate(zip(starts, ends)):
        if patterns is not None:
            colour = style.pattern_colour(patterns[p])
        else:
            colour = cmap((p if groups is None else int(groups[p])) % 10)
        marker, fill = style.HAND_MARKERS.get(hands[p] if hands is not None else "left")
        _draw_sequence(ax, x[s:e, 0], y2[s:e], colour, marker, fill)
    if legend and patterns is not None:
        _pattern_legend(ax, patterns, hands)
    if title:
        ax.set_title(title, fontsize=9)
    ax.set_xlabel("latent x₁")
    ax.set_ylabel("latent x₂")


def plot_latent_map(
    x, seq_starts, *, groups=None, var_grid=None, title=None, patterns=None, hands=None
):
    """Latent trajectories (one line per sequence, coloured by pattern) over an optional
    confidence image (the arguments of :func:`draw_latent_map`).

    Returns:
      ``matplotlib.figure.Figure``.
    """
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 5))
    draw_latent_map(ax, x, seq_starts, groups, var_grid, title, patterns=patterns, hands=hands)
    fig.tight_layout()
    return style.plain_ticks(fig)


def plot_latent_maps(panels, seq_starts, *, groups=None, patterns=None, hands=None, ncols=None):
    """Latent maps side by side (paper Figures 2/3); ``panels`` is a list of ``(title,
    x [N, Q], var_grid | None)`` or ``(title, x, var_grid, seq_starts, patterns, hands)``
    for panels of other data. Every panel keeps its own confidence scale (the models differ),
    under the shared label."""
    import matplotlib.pyplot as plt

    ncols = ncols or len(panels)
    nrows = -(-len(panels) // ncols)
    fig, axes = plt.subplots(nrows, ncols, figsize=(5.6 * ncols, 4.6 * nrows), squeeze=False)
    for ax, panel in zip(axes.flat, panels):
        title, xp, vg = panel[:3]
        starts, pats, hs = panel[3:6] if len(panel) == 6 else (seq_starts, patterns, hands)
        draw_latent_map(ax, xp, starts, groups, vg, title, patterns=pats, hands=hs)
    for ax in list(axes.flat)[len(panels) :]:
        ax.set_visible(False)
    fig.tight_layout()
    return style.plain_ticks(fig)


def plot_latent_poses(
    x,
    seq_starts,
    var_grid,
    points,
    joints,
    parents,
    names,
    *,
    patterns=None,
    hands=None,
    title: str | None = None,
    units: str = "",
    point_labels=None,
):
    """The paper's Figure 5: the latent map with its patterns, and poses synthesised at
    chosen grid points, each drawn large in its own panel (side view, z forward) and linked
    to its numbered point on the map.

    Args:
      x, seq_starts, var_grid, patterns, hands: as :func:`draw_latent_map`.
      points: ``[K, 2]`` latent points of the synthesised poses.
      joints: ``[K, J, 3]`` their FK joint positions (x lateral, y up, z forward).
      parents, names: the skeleton's joint parents and names.
      title: figure title.
      units: axis unit label.
      point_labels: ``[K]`` short captions under the poses.

    Returns:
      ``matplotlib.figure.Figure``.
    """
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    from jaxlrl.viz.motion import draw_stick  # pyplot only when a figure is drawn

    points = np.asarray(points, float)
    J = np.asarray(joints, float)
    K = len(points)
    fig = plt.figure(figsize=(max(12.0, 2.1 * K), 10.5))
    gs = fig.add_gridspec(2, K, height_ratios=[1.55, 1], hspace=0.12)
    ax = fig.add_subplot(gs[0, :])
    draw_latent_map(ax, x, seq_starts, None, var_grid, title, patterns=patterns, hands=hands)
    lo, hi = J.reshape(-1, 3).min(0) - 1.5, J.reshape(-1, 3).max(0) + 1.5
    pose_axes = []
    for k in range(K):
        ax.plot(*points[k], "o", ms=13, mfc="white", mec="0.1", mew=1.2, zorder=6)
        ax.text(*points[k], str(k + 1), ha="center", va="center", fontsize=8, zorder=7)
        pax = fig.add_subplot(gs[1, k])
        draw_stick(pax, J[k], parents, names, 2, 1, lw=2.2)
        pax.axhline(lo[1] + 1.5, color="0.7", lw=0.8)
        pax.set_xlim(lo[2], hi[2])
        pax.set_ylim(lo[1], hi[1])
        pax.set_aspect("equal")
        pax.set_xticks([])
        pax.set_yticks([])
        for side in pax.spines.values():
            side.set_color("0.8")
        pax.set_title(f"pose {k + 1} (side view)", fontsize=9, fontweight="bold")
        if point_labels is not None:
            pax.set_xlabel(point_labels[k], fontsize=7)
        pose_axes.append(pax)
    # link each point to its pose, in figure coordinates fixed after the layout is drawn
    fig.canvas.draw()
    to_fig = fig.transFigure.inverted()
    for k, pax in enumerate(pose_axes):
        a = to_fig.transform(ax.transData.transform(points[k]))
        b = to_fig.transform(pax.transAxes.transform((0.5, 1.13)))
        fig.add_artist(
            Line2D([a[0], b[0]], [a[1], b[1]], transform=fig.transFigure, color="0.4", lw=0.7)
        )
    return style.plain_ticks(fig)
