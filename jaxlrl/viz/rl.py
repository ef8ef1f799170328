"""Figures for the RL part: learning curves (paper Fig. 7) and greedy paths on a variance map.

Numpy in, matplotlib ``Figure`` out; no state, no jax.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

__all__ = ["plot_learning_curves", "plot_greedy_path"]


def plot_learning_curves(
    steps,
    returns,
    groups: Sequence[int] | None = None,
    labels: Sequence[str] | None = None,
    *,
    spread: str = "std",
    fig=None,
):
    """Steps and return per episode, mean ± spread over seeds, one line per group.

    Args:
      steps: ``[B, E]`` steps per episode.
      returns: ``[B, E]`` return per episode.
      groups: ``[B]`` group (e.g. task) of each learner; ``None``: one group.
      labels: a label per group id (sorted order).
      spread: ``"std"`` (mean ± 1 std) or ``"minmax"``.
      fig: an existing figure to draw into.

    Returns:
      The matplotlib ``Figure`` (two axes: steps, return).
    """
    import matplotlib.pyplot as plt

    steps, returns = np.asarray(steps, float), np.asarray(returns, float)
    if steps.ndim != 2 or steps.shape != returns.shape:
        raise ValueError(
            f"steps and returns must both be [B, E], got {steps.shape}, {returns.shape}"
        )
    groups = np.zeros(steps.shape[0], int) if groups is None else np.asarray(groups)
    fig = fig or plt.figure(figsize=(9, 3.5))
    ax1, ax2 = fig.subplots(1, 2)
    ep = np.arange(1, steps.shape[1] + 1)
    for i, g in enumerate(np.unique(groups)):
        label = labels[i] if labels is not None else f"task {g}"
        for ax, data in ((ax1, steps), (ax2, returns)):
            d = data[groups == g]
            m = d.mean(axis=0)
            lo, hi = (
                (m - d.std(axis=0), m + d.std(axis=0))
                if spread == "std"
                else (d.min(axis=0), d.max(axis=0))
            )
            ax.plot(ep, m, label=label)
            ax.fill_between(ep, lo, hi, alpha=0.2)
    ax1.set(xlabel="episode", ylabel="steps per episode")
    ax2.set(xlabel="episode", ylabel="return per episode")
    ax2.legend(fontsize="small")
    fig.tight_layout()
    return fig


def plot_greedy_path(
    gx, gy, variance, path, *, target=None, obstacle=None, ax=None, title: str | None = None
):
    """A greedy path drawn over the 2-D variance map.

    Args:
      gx: ``[nx]`` grid x coordinates; gy: ``[ny]``.
      variance: ``[S]`` (S = nx·ny, state ``s = ix * ny + iy``).
      path: state ids (``-1`` padding is ignored), or ``[P, L]`` several paths.
      target, obstacle: optional ``[S]`` bool maps to outline.
      ax: an existing axes.

    Returns:
      The matplotlib ``Figure``.
    """
    import matplotlib.pyplot as plt

    gx, gy = np.asarray(gx, float), np.asarray(gy, float)
    nx, ny = gx.size, gy.size
    var = np.asarray(variance, float).reshape(nx, ny)
    if ax is None:
        fig, ax = plt.subplots(figsize=(5, 4))
    else:
        fig = ax.figure
    # log scale: the confident (low-variance) band around the data spans decades
    mesh = ax.pcolormesh(gx, gy, np.log10(np.maximum(var, 1e-12)).T, shading="auto", cmap="viridis")
    fig.colorbar(mesh, ax=ax, label="log10 predictive variance")
    for m, color in ((target, "red"), (obstacle, "white")):
        if m is not None:
            ax.contour(
                gx,
                gy,
                np.asarray(m, float).reshape(nx, ny).T,
                levels=[0.5],
                colors=color,
                linewidths=1.5,
            )
    paths = np.atleast_2d(np.asarray(path))
    for p in paths:
        p = p[p >= 0]
        ix, iy = p // ny, p % ny
        ax.plot(gx[ix], gy[iy], "-o", color="orange", ms=3, lw=1.5)
        if p.size:
            ax.plot(gx[ix[0]], gy[iy[0]], "s", color="white", ms=6)
    ax.set(xlabel="latent x1", ylabel="latent x2", title=title or "greedy path")
    return fig
