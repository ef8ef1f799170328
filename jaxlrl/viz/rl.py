"""Figures for the RL part: learning curves and greedy paths on the confidence map (the
paper's Figure 7), in the shared visual language of :mod:`jaxlrl.viz.style`.

Numpy in, matplotlib ``Figure`` out; no state, no jax.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from jaxlrl.errors import JaxlrlError
from jaxlrl.viz import style

__all__ = ["draw_curve_band", "plot_greedy_path", "plot_learning_curves", "plot_task_panels"]

#: Percentiles of the band drawn around the mean learning curve.
BAND_PERCENTILES = (10.0, 90.0)


def draw_curve_band(
    ax,
    data,
    *,
    colour: str,
    label: str | None = None,
    limits: tuple[float, float] | None = None,
    best: int | None = None,
    percentiles: tuple[float, float] = BAND_PERCENTILES,
):
    """Mean over seeds of ``data [K, E]`` with a percentile band, clipped to ``limits`` (the
    feasible range: no fewer than 0 steps, no more than the largest possible return), and
    the best learner's own curve (row ``best``) drawn on top. The mean is ``ax.lines[0]``
    of a fresh axes."""
    d = np.asarray(data, np.float64)
    ep = np.arange(1, d.shape[1] + 1)
    lo, hi = np.percentile(d, percentiles, axis=0)
    m = d.mean(axis=0)
    if limits is not None:
        lo, hi, m = (np.clip(a, *limits) for a in (lo, hi, m))
    ax.plot(ep, m, color=colour, lw=1.4, label=label or "mean over seeds", zorder=3)
    ax.fill_between(
        ep,
        lo,
        hi,
        color=colour,
        alpha=0.22,
        lw=0,
        label=f"{percentiles[0]:.0f}–{percentiles[1]:.0f}th percentile",
        zorder=2,
    )
    if best is not None:
        b = d[best] if limits is None else np.clip(d[best], *limits)
        ax.plot(ep, b, color="0.1", lw=0.8, alpha=0.9, label="best learner", zorder=4)
    if limits is not None:
        shown = np.concatenate([lo, hi, m] + ([b] if best is not None else []))
        pad = 0.05 * max(float(np.ptp(shown)), 1e-9)
        ax.set_ylim(
            max(limits[0], float(shown.min())) - pad, min(limits[1], float(shown.max())) + pad
        )


def plot_learning_curves(
    steps,
    returns,
    groups: Sequence[int] | None = None,
    labels: Sequence[str] | None = None,
    *,
    step_limits: tuple[float, float] | None = None,
    return_limits: tuple[float, float] | None = None,
    fig=None,
):
    """Steps (upper) and return (lower) per episode, mean and percentile band over seeds, one
    colour per group, on two axes.

    Args:
      steps: ``[B, E]`` steps per episode.
      returns: ``[B, E]`` return per episode.
      groups: ``[B]`` group (e.g. task) of each learner; ``None``: one group.
      labels: a label per group id (sorted order).
      step_limits, return_limits: the feasible ranges the curves are clipped to.
      fig: an existing figure to draw into.

    Returns:
      The matplotlib ``Figure`` (two axes: steps, return).
    """
    import matplotlib
    import matplotlib.pyplot as plt

    steps, returns = np.asarray(steps, float), np.asarray(returns, float)
    if steps.ndim != 2 or steps.shape != returns.shape:
        raise JaxlrlError(
            f"steps and returns must both be [B, E], got {steps.shape}, {returns.shape}",
            field="steps",
        )
    groups = np.zeros(steps.shape[0], int) if groups is None else np.asarray(groups)
    fig = fig or plt.figure(figsize=(7, 5.5))
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    cmap = matplotlib.colormaps["tab10"]
    for i, g in enumerate(np.unique(groups)):
        label = labels[i] if labels is not None else f"task {g}"
        for ax, data, lim in ((ax1, steps, step_limits), (ax2, returns, return_limits)):
            draw_curve_band(ax, data[groups == g], colour=cmap(i % 10), label=label, limits=lim)
    ax1.set(ylabel="steps per episode")
    ax2.set(xlabel="episode", ylabel="return per episode")
    ax2.legend(fontsize="small")
    fig.tight_layout()
    return style.plain_ticks(fig)


def _mask_image(ax, gx, gy, mask, *, colour: str, hatch: str | None, zorder: float, alpha: float):
    nx, ny = gx.size, gy.size
    m = np.asarray(mask, float).reshape(nx, ny).T
    if not m.any():
        return
    import matplotlib

    if hatch is None:
        cs = ax.contourf(gx, gy, m, levels=[0.5, 1.5], colors=[colour], alpha=alpha)
    else:  # hatch only, in the obstacle's colour, over a light wash so it reads on dark areas
        with matplotlib.rc_context({"hatch.color": colour, "hatch.linewidth": 1.2}):
            cs = ax.contourf(
                gx, gy, m, levels=[0.5, 1.5], colors=["white"], alpha=0.35, hatches=[hatch]
            )
    cs.set_zorder(zorder)
    line = ax.contour(gx, gy, m, levels=[0.5], colors=[colour], linewidths=1.4)
    line.set_zorder(zorder + 0.1)


def _draw_paths(ax, gx, gy, paths) -> None:
    """Each ``[L]`` state path (``-1`` padding ignored) as a line, its start a white square."""
    ny = gy.size
    for p in paths:
        p = p[p >= 0]
        ix, iy = p // ny, p % ny
        ax.plot(
            gx[ix],
            gy[iy],
            "-o",
            color=style.PATH,
            ms=2.5,
            lw=1.6,
            zorder=5,
            path_effects=style.path_effects(),
        )
        if p.size:
            ax.plot(gx[ix[0]], gy[iy[0]], "s", color="white", mec="0.1", ms=6, zorder=6)


def plot_greedy_path(
    gx,
    gy,
    variance,
    path,
    *,
    target=None,
    obstacle=None,
    ax=None,
    title: str | None = None,
    fine=None,
    norm=None,
    colorbar: bool = True,
    legend: bool = True,
):
    """A greedy path drawn over the confidence map.

    Args:
      gx: ``[nx]`` grid x coordinates; gy: ``[ny]``.
      variance: ``[S]`` (S = nx·ny, state ``s = ix * ny + iy``).
      path: state ids (``-1`` padding is ignored), or ``[P, L]`` several paths.
      target, obstacle: optional ``[S]`` bool maps: the target filled green, the obstacle
        hatched red and outlined, drawn above the target.
      ax: an existing axes.
      title: axes title.
      fine: ``(fgx, fgy, fvar)`` the variance on a finer grid over the same extent, for a
        smooth image (default: the grid's own, interpolated).
      norm: shared confidence normalisation.
      colorbar, legend: draw them.

    Returns:
      The matplotlib ``Figure``; the path is ``ax.lines[0]`` of a fresh axes.
    """
    import matplotlib.pyplot as plt

    from jaxlrl.viz.latent import draw_confidence

    gx, gy = np.asarray(gx, float), np.asarray(gy, float)
    if ax is None:
        fig, ax = plt.subplots(figsize=(5.2, 4))
    else:
        fig = ax.figure
    draw_confidence(
        ax, fine if fine is not None else (gx, gy, variance), norm=norm, colorbar=colorbar
    )
    if target is not None:
        _mask_image(ax, gx, gy, target, colour=style.TARGET, hatch=None, zorder=2, alpha=0.55)
    if obstacle is not None:
        _mask_image(
            ax,
            gx,
            gy,
            obstacle,
            colour=style.OBSTACLE,
            hatch=style.OBSTACLE_HATCH,
            zorder=3,
            alpha=1.0,
        )
    _draw_paths(ax, gx, gy, np.atleast_2d(np.asarray(path)))
    ax.set_xlim(gx[0], gx[-1])
    ax.set_ylim(gy[0], gy[-1])
    ax.set(xlabel="latent x₁", ylabel="latent x₂", title=title or "greedy path")
    if legend:
        has_obst = obstacle is not None and np.asarray(obstacle).any()
        ax.legend(
            handles=style.box_legend_handles(obstacle=has_obst),
            loc="lower left",
            fontsize=6,
            framealpha=0.85,
        )
    return style.plain_ticks(fig)


def plot_task_panels(panels: Sequence[dict], *, fine=None, norm=None, curves: bool = True):
    """The paper's Figure 7: one column per task — the best path on the confidence map
    (top), steps per episode (middle) and return per episode (bottom), mean and percentile
    band over seeds clipped to the feasible range, the best learner's curve on top.

    Args:
      panels: per task a dict with ``title``, ``gx``, ``gy``, ``variance [S]``, ``path``,
        ``target [S]``, ``obstacle [S]``, ``steps [K, E]``, ``returns [K, E]``, ``best``
        (row of the best learner), ``step_limits`` and ``return_limits``.
      fine: the finer variance grid for the map backgrounds.
      norm: shared confidence normalisation.
      curves: draw the learning curves (off: the paths only, e.g. for the exact optimum of
        value iteration, which has no episodes).

    Returns:
      The matplotlib ``Figure``.
    """
    import matplotlib.pyplot as plt

    T = len(panels)
    rows, ratios = (3, [1.25, 1, 1]) if curves else (1, [1])
    fig, axes = plt.subplots(
        rows,
        T,
        figsize=(4.3 * T, 9.6 if curves else 3.9),
        squeeze=False,
        gridspec_kw={"height_ratios": ratios},
    )
    for t, pn in enumerate(panels):
        plot_greedy_path(
            pn["gx"],
            pn["gy"],
            pn["variance"],
            pn["path"],
            target=pn["target"],
            obstacle=pn["obstacle"],
            ax=axes[0, t],
            title=pn["title"],
            fine=fine,
            norm=norm,
            colorbar=t == T - 1,
            legend=t == 0 or bool(np.asarray(pn["obstacle"]).any()),
        )
        if not curves:
            continue
        for row, key, lim, ylabel in (
            (1, "steps", "step_limits", "steps per episode"),
            (2, "returns", "return_limits", "return per episode"),
        ):
            ax = axes[row, t]
            draw_curve_band(ax, pn[key], colour="#1f77b4", limits=pn[lim], best=pn["best"])
            if key == "returns":
                ax.axhline(pn[lim][1], color="0.4", lw=0.8, ls=":", label="largest possible return")
            ax.set_ylabel(ylabel if t == 0 else "")
            ax.grid(alpha=0.3)
        axes[2, t].set_xlabel("episode (log scale)")
        for row in (1, 2):
            axes[row, t].set_xscale("log")
    if not curves:
        fig.tight_layout()
        return style.plain_ticks(fig)
    axes[1, 0].legend(fontsize=7, loc="upper right")
    axes[2, 0].legend(
        handles=[axes[2, 0].lines[-1]], fontsize=7, loc="lower right", framealpha=0.85
    )
    fig.tight_layout()
    return style.plain_ticks(fig)
