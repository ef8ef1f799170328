"""Latent-map figures (numpy in, matplotlib Figure out).

Shape legend: ``N`` frames, ``P`` sequences, ``S`` grid states.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "PATTERN_ORDER",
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


def draw_latent_map(ax, x, seq_starts, groups=None, var_grid=None, title=None) -> None:
    """Draws latent trajectories over an optional log-variance image into ``ax`` (the
    arguments of :func:`plot_latent_map`)."""
    x = np.asarray(x)
    n = x.shape[0]
    starts = np.asarray(seq_starts, dtype=np.int64)
    ends = np.append(starts[1:], n)
    if var_grid is not None:
        gx, gy, var = var_grid
        im = ax.imshow(
            np.log10(np.asarray(var).reshape(len(gx), len(gy)).T + 1e-12),
            origin="lower",
            extent=(gx[0], gx[-1], gy[0], gy[-1]),
            aspect="auto",
            cmap="gray_r",
        )
        ax.figure.colorbar(im, ax=ax, label="log10 predictive variance")
    cmap = __import__("matplotlib").colormaps["tab10"]
    for p, (s, e) in enumerate(zip(starts, ends)):
        g = p if groups is None else int(groups[p])
        ax.plot(
            x[s:e, 0],
            x[s:e, 1] if x.shape[1] > 1 else np.zeros(e - s),
            "-o",
            ms=2,
            lw=0.8,
            color=cmap(g % 10),
        )
    if title:
        ax.set_title(title)
    ax.set_xlabel("x1")
    ax.set_ylabel("x2")


def plot_latent_map(x, seq_starts, *, groups=None, var_grid=None, title=None):
    """Latent trajectories (one line per sequence, coloured by group) over an optional
    log-variance image.

    Args:
      x: ``[N, Q]`` latents (the first two dims are drawn).
      seq_starts: ``[P]`` first frame of each sequence.
      groups: ``[P]`` integer group (pattern) per sequence, for colours.
      var_grid: ``(gx [nx], gy [ny], var [S])`` with ``s = ix * ny + iy``.
      title: axes title.

    Returns:
      ``matplotlib.figure.Figure``.
    """
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 5))
    draw_latent_map(ax, x, seq_starts, groups, var_grid, title)
    fig.tight_layout()
    return fig


def plot_latent_maps(panels, seq_starts, *, groups=None):
    """Side-by-side latent maps; ``panels`` is a list of ``(title, x [N, Q], var_grid|None)``."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(panels), figsize=(6 * len(panels), 5), squeeze=False)
    for ax, (title, x, vg) in zip(axes[0], panels):
        draw_latent_map(ax, x, seq_starts, groups, vg, title)
    fig.tight_layout()
    return fig
