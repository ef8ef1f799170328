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


def test_curve_band_is_clipped_to_the_feasible_range_and_best_is_on_top():
    import matplotlib.pyplot as plt

    from jaxlrl.viz.rl import draw_curve_band

    # 3 seeds, 4 episodes; values outside [0, 10] must not be drawn
    d = np.array([[-5.0, 2, 3, 12], [1, 2, 3, 4], [2, 2, 3, 20]])
    fig, ax = plt.subplots()
    draw_curve_band(ax, d, colour="C0", limits=(0.0, 10.0), best=1)
    mean, best = ax.lines
    np.testing.assert_allclose(mean.get_ydata(), np.clip(d.mean(0), 0, 10))
    np.testing.assert_allclose(best.get_ydata(), d[1])
    assert best.get_zorder() > mean.get_zorder()
    band = ax.collections[0].get_paths()[0].vertices[:, 1]
    assert band.min() >= 0.0 and band.max() <= 10.0
    # the percentile band (10th-90th) of the last episode, clipped
    lo, hi = np.percentile(d[:, -1], [10, 90])
    assert np.isclose(band, min(hi, 10.0)).any() and np.isclose(band, lo).any()
    plt.close(fig)


def test_spread_states_picks_far_apart_poses_from_the_start():
    from jaxlrl.pipeline.figures import spread_states

    # 5 states whose (single) joint sits at x = 0, 1, 2, 10, 11
    joints = np.zeros((5, 1, 3))
    joints[:, 0, 0] = [0, 1, 2, 10, 11]
    assert spread_states(joints, np.arange(5), 0, 3).tolist() == [0, 4, 2]
    # a start outside the candidates falls back to the first candidate
    assert spread_states(joints, np.array([1, 3]), 0, 5).tolist() == [1, 3]


def test_task_panels_one_column_per_task_and_paths_only_without_curves():
    import matplotlib.pyplot as plt

    from jaxlrl.viz.rl import plot_task_panels

    gx, gy = np.linspace(0, 1, 4), np.linspace(0, 2, 3)
    pn = {
        "title": "t",
        "gx": gx,
        "gy": gy,
        "variance": np.linspace(1e-3, 1.0, 12),
        "path": np.array([0, 4, 8]),
        "target": np.arange(12) == 8,
        "obstacle": np.arange(12) == 4,
        "steps": np.array([[5.0, 3.0], [7.0, 2.0]]),
        "returns": np.array([[-1.0, 9.0], [-3.0, 8.0]]),
        "best": 0,
        "step_limits": (0.0, 10.0),
        "return_limits": (-20.0, 10.0),
    }
    full = plot_task_panels([pn, pn])
    assert len(full.axes) == 3 * 2 + 1  # maps, steps, returns per task, one colour bar
    np.testing.assert_allclose(full.axes[0].lines[0].get_xdata(), gx[[0, 1, 2]])
    paths = plot_task_panels([pn, pn], curves=False)
    assert len(paths.axes) == 2 + 1
    plt.close(full)
    plt.close(paths)
