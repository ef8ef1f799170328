"""Figures of a planning run: the reachable punching area (paper Figure 6) and Figure 7 panels."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

__all__ = ["plot_reach", "box_edges"]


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


def plot_reach(
    fist,
    variance,
    *,
    forward_min: float | None = None,
    boxes: Sequence[tuple] = (),
    data_fist=None,
    title: str | None = None,
):
    """Reachable punching area: fist positions of all grid states (paper Figure 6).

    Args:
      fist: ``[S, 3]`` fist position per grid state (body frame, data units; z forward).
      variance: ``[S]`` GP variance per state (colour: log10).
      forward_min: keep states with forward reach ``z > forward_min`` (the paper keeps
        z > 15); ``None`` keeps the upper half of the z range.
      boxes: ``(lo, hi, colour, label)`` AABBs to draw (targets/obstacles).
      data_fist: ``[N, 3]`` fist positions of the training frames (drawn small, grey).
      title: figure title.

    Returns:
      The matplotlib Figure (3-D scatter plus side and front projections).
    """
    import matplotlib.pyplot as plt

    fist = np.asarray(fist, float)
    variance = np.asarray(variance, float)
    if forward_min is None:
        forward_min = float(np.median(fist[:, 2]))
    keep = fist[:, 2] > forward_min
    c = np.log10(variance[keep] + 1e-12)
    fig = plt.figure(figsize=(15, 5))
    ax3 = fig.add_subplot(1, 3, 1, projection="3d")
    sc = ax3.scatter(fist[keep, 0], fist[keep, 2], fist[keep, 1], c=c, s=4, cmap="viridis_r")
    ax3.set_xlabel("x (lateral)")
    ax3.set_ylabel("z (forward)")
    ax3.set_zlabel("y (up)")
    views = [
        (fig.add_subplot(1, 3, 2), 2, 1, "side view: z forward, y up"),
        (fig.add_subplot(1, 3, 3), 0, 1, "front view: x lateral, y up"),
    ]
    for ax, h, v, name in views:
        if data_fist is not None:
            d = np.asarray(data_fist)
            ax.scatter(d[:, h], d[:, v], s=2, c="0.7", label="training frames")
        ax.scatter(fist[keep, h], fist[keep, v], c=c, s=4, cmap="viridis_r")
        ax.set_title(name)
        ax.set_aspect("equal", adjustable="datalim")
    for lo, hi, colour, label in boxes:
        for e in box_edges(lo, hi):
            ax3.plot(e[:, 0], e[:, 2], e[:, 1], color=colour, lw=1)
        for ax, h, v, _ in views:
            ax.add_patch(
                plt.Rectangle(
                    (lo[h], lo[v]),
                    hi[h] - lo[h],
                    hi[v] - lo[v],
                    fill=False,
                    ec=colour,
                    lw=1.5,
                    label=label,
                )
            )
    fig.colorbar(sc, ax=[a for a, *_ in views], label="log10 GP variance", shrink=0.8)
    views[0][0].legend(loc="lower left", fontsize=7)
    fig.suptitle(
        title
        or f"reachable punching area: {int(keep.sum())} grid states with z > {forward_min:.1f}"
    )
    return fig
