"""RL figures: they draw what they are given."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import numpy as np  # noqa: E402

from jaxlrl.viz.rl import plot_greedy_path, plot_learning_curves  # noqa: E402


def test_learning_curves_mean_over_seeds():
    steps = np.array([[10, 8], [20, 4], [5, 5]])
    rets = -steps.astype(float)
    fig = plot_learning_curves(steps, rets, groups=[0, 0, 1], labels=["a", "b"])
    ax1 = fig.axes[0]
    np.testing.assert_allclose(ax1.lines[0].get_ydata(), [15, 6])
    np.testing.assert_allclose(ax1.lines[1].get_ydata(), [5, 5])


def test_greedy_path_coordinates():
    gx, gy = np.linspace(0, 1, 4), np.linspace(0, 2, 3)
    var = np.arange(12.0)
    fig = plot_greedy_path(gx, gy, var, np.array([0, 4, 8, -1]), target=np.arange(12) == 8)
    line = fig.axes[0].lines[0]
    np.testing.assert_allclose(line.get_xdata(), gx[[0, 1, 2]])
    np.testing.assert_allclose(line.get_ydata(), gy[[0, 1, 2]])
