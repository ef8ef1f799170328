"""Figures of a planning run: the reachable punching area (the paper's Figure 6), in the
shared visual language of :mod:`jaxlrl.viz.style`."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from jaxlrl.viz import style

__all__ = ["box_edges", "plot_reach", "reach_span"]


def box_edges(lo, hi) -> list[np.ndarray]:
    """The 12 edges of an AABB as ``[2, 3]`` segments."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    corners = np.array(
        [[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]
    )
    edges = []
    for i in range(8):
        for j in range(i + 1, 8):
            if np.sum(corners[i] != corners[j]) == 1:
                edges.append(corners[[i, j]])
    return edges


def _triangles(fist: np.ndarray, keep: np.ndarray, conf: np.ndarray):
    """Each grid cell's two triangles whose three corners are kept: ``[C, 3, 3]`` corners
    and ``[C]`` mean confidence (the surface of the kept states over the latent grid)."""
    c00, c10 = (slice(None, -1), slice(None, -1)), (slice(1, None), slice(None, -1))
    c11, c01 = (slice(1, None), slice(1, None)), (slice(None, -1), slice(1, None))
    tris, confs = [], []
    for corners in ((c00, c10, c11), (c00, c11, c01)):
        k = np.logical_and.reduce([keep[c] for c in corners])
        tris.append(np.stack([fist[c][k] for c in corners], axis=1))
        confs.append(np.mean([conf[c][k] for c in corners], axis=0))
    return np.concatenate(tris), np.concatenate(confs)


def reach_span(points, data_ends=None, boxes=(), *, margin: float = 0.08) -> np.ndarray:
    """Axis ranges ``[3, 2]`` (lo, hi per x, y, z) of what a reach figure is about: the
    drawn grid states, the data's end-points and the boxes, plus ``margin`` of the largest
    extent on every side (the training frames' cloud is drawn but does not set the range)."""
    parts = [np.asarray(points, float).reshape(-1, 3)]
    if data_ends is not None:
        parts.append(np.asarray(data_ends, float).reshape(-1, 3))
    parts += [np.asarray([lo, hi], float) for lo, hi, *_ in boxes]
    pts = np.concatenate(parts)
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    if not len(pts):
        return np.array([[-1.0, 1.0]] * 3)
    lo, hi = pts.min(0), pts.max(0)
    pad = margin * max(float(np.max(hi - lo)), 1e-9)
    return np.stack([lo - pad, hi + pad], axis=1)


def _to3(p: np.ndarray) -> np.ndarray:
    """Plot axes of the 3-D panel: x lateral, z forward (depth), y up."""
    return p[..., [0, 2, 1]]


def _box_rect(lo, hi, kind: str, label: str, h: int, v: int):
    """A box's rectangle in the projection on axes ``(h, v)``: the target filled green, an
    obstacle hatched red above it."""
    import matplotlib.pyplot as plt

    lo, hi = np.asarray(lo), np.asarray(hi)
    if kind == "target":
        rect = {"fill": True, "fc": style.TARGET, "ec": style.TARGET, "alpha": 0.35, "zorder": 3}
    else:
        rect = {"fill": False, "ec": style.OBSTACLE, "hatch": style.OBSTACLE_HATCH, "zorder": 3.5}
    return plt.Rectangle((lo[h], lo[v]), hi[h] - lo[h], hi[v] - lo[v], label=label, lw=1.5, **rect)


def _draw_3d(ax3, fist, keep, conf, norm, cmap, span, *, units: str, data_ends, boxes) -> None:
    """The 3-D panel: the kept states' surface and points, the data's end-points, the boxes'
    edges."""
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    tris, tc = _triangles(fist, keep, conf)
    if len(tris):
        poly = Poly3DCollection(
            _to3(tris), facecolors=cmap(norm(tc)), edgecolors="0.35", linewidths=0.2, alpha=0.9
        )
        ax3.add_collection3d(poly)
    ax3.scatter(
        *_to3(fist[keep]).T,
        c=conf[keep],
        cmap=style.CONFIDENCE_CMAP,
        norm=norm,
        s=9,
        depthshade=False,
    )
    has_ends = data_ends is not None and len(data_ends)
    if has_ends:
        de = _to3(np.asarray(data_ends, float))
        ax3.scatter(*de.T, marker="^", c="black", s=22, depthshade=False, label="data end-points")
    for lo, hi, kind, _ in boxes:
        colour = style.TARGET if kind == "target" else style.OBSTACLE
        ls = "-" if kind == "target" else "--"
        for e in box_edges(lo, hi):
            ax3.plot(*_to3(e).T, color=colour, lw=0.9, alpha=0.55, ls=ls)
    ax3.set_xlabel(f"x lateral ({units})", fontsize=8)
    ax3.set_ylabel(f"z forward ({units})", fontsize=8)
    ax3.set_zlabel(f"y up ({units})", fontsize=8)
    ax3.set_xlim(*span[0])
    ax3.set_ylim(*span[2])
    ax3.set_zlim(*span[1])
    ax3.view_init(elev=18, azim=-62)
    if has_ends:
        ax3.legend(loc="upper left", fontsize=7)


def _draw_view(
    ax, h, v, name, pk, ck, norm, span, *, threshold, units, data_ends, data_fist, boxes
):
    """One projection panel on axes ``(h, v)``: the training frames' fists, the kept states
    (``pk [K, 3]``, confidence ``ck [K]``), the data's end-points, the boxes and (side view)
    the threshold. Returns the states' scatter (for the colour bar)."""
    if data_fist is not None:
        d = np.asarray(data_fist)
        ax.scatter(d[:, h], d[:, v], s=2, c="0.75", label="training frames", zorder=1)
    sc = ax.scatter(
        pk[:, h],
        pk[:, v],
        c=ck,
        cmap=style.CONFIDENCE_CMAP,
        norm=norm,
        s=6,
        label="confident grid states",
        zorder=2,
    )
    if data_ends is not None and len(data_ends):
        de = np.asarray(data_ends)
        ax.scatter(
            de[:, h], de[:, v], marker="^", c="black", s=22, label="data end-points", zorder=4
        )
    for lo, hi, kind, label in boxes:
        ax.add_patch(_box_rect(lo, hi, kind, label, h, v))
    if h == 2:
        ax.axvline(threshold, color="0.3", lw=0.8, ls=":", label=f"z = {threshold:g}")
    ax.set_title(name, fontsize=9)
    ax.set_xlabel(("z forward" if h == 2 else "x lateral") + f" ({units})", fontsize=8)
    ax.set_ylabel(f"y up ({units})", fontsize=8)
    ax.set_xlim(*span[h])
    ax.set_ylim(*span[v])
    ax.set_aspect("equal", adjustable="box")
    return sc


def plot_reach(
    fist,
    variance,
    keep,
    *,
    threshold: float,
    units: str,
    data_ends=None,
    data_fist=None,
    boxes: Sequence[tuple] = (),
    title: str | None = None,
):
    """Reachable punching area (paper Figure 6): the fist positions of the confident grid
    states past the forward threshold as a 3-D surface over the latent grid, beside the
    training data's own end-points, and side and front projections.

    Args:
      fist: ``[nx, ny, 3]`` fist position of every grid state, in the task reading (x
        lateral, y up, z forward).
      variance: ``[nx, ny]`` GP variance per state.
      keep: ``[nx, ny]`` bool, the states drawn (confident and ``z > threshold``).
      threshold: the forward threshold (for the title).
      units: the reading's name (axis labels), e.g. ``"inch from the root"``.
      data_ends: ``[P, 3]`` the training sequences' end-points (fist at each punch's
        farthest forward reach), same reading.
      data_fist: ``[N, 3]`` every training frame's fist, same reading (small grey dots).
      boxes: ``(lo, hi, kind, label)`` with kind ``"target"`` or ``"obstacle"``.
      title: figure title (default: the counts).

    Returns:
      The matplotlib Figure.
    """
    import matplotlib.pyplot as plt

    fist = np.asarray(fist, float)
    keep = np.asarray(keep, bool)
    span = reach_span(fist[keep], data_ends, boxes)
    conf = style.confidence(variance)
    norm = style.confidence_norm(np.asarray(variance)[keep] if keep.any() else variance)
    fig = plt.figure(figsize=(16, 5.6))
    gs = fig.add_gridspec(1, 3, width_ratios=[1.35, 1, 1], wspace=0.3)
    ax3 = fig.add_subplot(gs[0], projection="3d")
    cmap = plt.get_cmap(style.CONFIDENCE_CMAP)
    _draw_3d(ax3, fist, keep, conf, norm, cmap, span, units=units, data_ends=data_ends, boxes=boxes)
    views = [
        (fig.add_subplot(gs[1]), 2, 1, "side view (z forward, y up)"),
        (fig.add_subplot(gs[2]), 0, 1, "front view (x lateral, y up)"),
    ]
    for ax, h, v, name in views:
        sc = _draw_view(
            ax,
            h,
            v,
            name,
            fist[keep],
            conf[keep],
            norm,
            span,
            threshold=threshold,
            units=units,
            data_ends=data_ends,
            data_fist=data_fist,
            boxes=boxes,
        )
    fig.colorbar(sc, ax=[views[0][0], views[1][0]], label=style.CONFIDENCE_LABEL, shrink=0.85)
    views[0][0].legend(loc="lower left", fontsize=6, framealpha=0.85)
    n_data = 0 if data_fist is None else int((np.asarray(data_fist)[:, 2] > threshold).sum())
    fig.suptitle(
        title
        or (
            f"reachable punching area: {int(keep.sum())} confident grid states put the fist past "
            f"z > {threshold:g} ({units})"
            + ("" if data_fist is None else f"; the data: {n_data} of {len(data_fist)} frames")
        ),
        fontsize=10,
    )
    return style.plain_ticks(fig)
