"""The figure functions' optional precomputed inputs: the dataset's FK (``data_joints``) and
the Figure 2/3 confidence grids (``var_grids``) give the same figures and numbers as when
they are computed inside, are really used, and a wrongly shaped FK is refused by name."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from jaxlrl.cli import main
from jaxlrl.errors import JaxlrlError
from jaxlrl.motion import fk_numpy
from jaxlrl.pipeline import compare as PC
from jaxlrl.pipeline import figures as PF
from jaxlrl.pipeline.punch import plan_punches
from jaxlrl.pipeline.restore import load_run
from jaxlrl.pipeline.rundir import RunDir

SMALL_DEMO = [
    "--variations",
    "2",
    "--fit-iters",
    "8",
    "--grid",
    "20",
    "16",
    "--max-move-step",
    "none",
    "--seeds",
    "2",
    "--episodes",
    "20",
    "--no-animate",
]


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("figinputs") / "demo"
    assert main(["demo", "--out", str(out), "--json", *SMALL_DEMO]) == 0
    loaded = load_run(out)
    compare = PC.compare_models(out, loaded.dataset, loaded.model, None, fit=False)
    return out, loaded, compare


def _pixels(path) -> np.ndarray:
    with Image.open(path) as im:
        return np.asarray(im.convert("RGB"))


def test_reach_stats_uses_the_given_fk_and_equals_its_own(run):
    _, L, _ = run
    ds, reading = L.dataset, L.result.task_file.reading
    fk = fk_numpy(ds.skeleton, ds.Y)
    own = PF.reach_stats(ds, L.model, L.grid, reading)
    assert PF.reach_stats(ds, L.model, L.grid, reading, data_joints=fk) == own
    behind = fk * np.array([1.0, 1.0, -1.0])  # every punch thrown backwards
    past = PF.reach_stats(ds, L.model, L.grid, reading, data_joints=behind)
    assert own["data_frames_past"] > 0 and past["data_frames_past"] < own["data_frames_past"]


def test_a_wrongly_shaped_fk_is_refused_by_name(run):
    _, L, _ = run
    ds = L.dataset
    fk = fk_numpy(ds.skeleton, ds.Y)
    with pytest.raises(JaxlrlError, match="data_joints"):
        PF.reach_stats(ds, L.model, L.grid, data_joints=fk[:-1])
    with pytest.raises(JaxlrlError, match="data_joints"):
        PF.fig6_figure(ds, L.model, L.grid, data_joints=fk[..., :2].reshape(len(fk), -1))


def test_write_figures_with_given_fk_draws_the_same_files_in_the_same_order(run, tmp_path):
    _, L, compare = run
    ds, model, grid, result = L.dataset, L.model, L.grid, L.result
    punches = tuple(plan_punches(model, ds, result))
    outs = {}
    for name, fk in (("own", None), ("given", fk_numpy(ds.skeleton, ds.Y))):
        rd = RunDir.create(tmp_path / name, default_name="x")
        written = PF.write_figures(
            rd, ds, model, grid, result, punches=punches, compare=compare, data_joints=fk
        )
        outs[name] = (rd.path, [str(rd.relative([p])[0]) for p in written])
    assert outs["own"][1] == outs["given"][1]
    order = [p for p in outs["own"][1] if p.startswith("figures/fig")]
    assert order == [f"figures/{n}.png" for n in ("fig2_3", "fig5", "fig6", "fig7")]
    for rel in outs["own"][1]:
        a, b = _pixels(outs["own"][0] / rel), _pixels(outs["given"][0] / rel)
        assert a.shape == b.shape and np.array_equal(a, b), rel


def test_comparison_models_given_as_a_callable_are_awaited_once_and_drawn_the_same(run, tmp_path):
    """A run hands write_figures a callable that waits for its background comparison fits:
    it is called once, after the other figures, and draws what the models themselves draw;
    a callable that returns no models draws no fig2_3 (control)."""
    _, L, compare = run
    ds, model, grid, result = L.dataset, L.model, L.grid, L.result
    punches = tuple(plan_punches(model, ds, result))
    calls = []

    def later(models):
        def wait():
            calls.append(sorted(p.name for p in (rd.path / "figures").glob("*.png")))
            return models

        return wait

    outs = {}
    for name, given in (("dict", compare), ("callable", later(compare)), ("none", later({}))):
        rd = RunDir.create(tmp_path / name, default_name="x")
        written = PF.write_figures(
            rd, ds, model, grid, result, punches=punches, compare=given, animate=False
        )
        outs[name] = (rd.path, [str(rd.relative([p])[0]) for p in written])
    assert len(calls) == 2  # once per callable
    assert {"fig5.png", "fig6.png", "fig7.png"} <= set(calls[0]) and "fig2_3.png" not in calls[0]
    assert outs["callable"][1] == outs["dict"][1]
    assert outs["none"][1] == [p for p in outs["dict"][1] if p != "figures/fig2_3.png"]
    assert "figures/fig2_3.png" in outs["dict"][1]
    for rel in outs["dict"][1]:
        a, b = _pixels(outs["dict"][0] / rel), _pixels(outs["callable"][0] / rel)
        assert a.shape == b.shape and np.array_equal(a, b), rel


def test_fig2_3_draws_the_given_confidence_grids(run):
    _, _, compare = run
    assert len({k for _, k in compare}) == 2
    grids = PC.dispatch_var_grids(compare)
    same = PC.draw_fig2_3(compare, grids)
    own = PC.draw_fig2_3(compare)
    key = next(iter(grids))
    gx, gy, var = grids[key]
    flat = {key: (gx, gy, np.full(np.asarray(var).size, float(np.max(np.asarray(var)))))}
    other = PC.draw_fig2_3(compare, {**grids, **flat})  # one panel uniformly unconfident

    def images(fig):
        fig.canvas.draw()
        return [np.asarray(ax.images[0].get_array()) for ax in fig.axes if ax.images]

    for a, b in zip(images(same), images(own)):
        np.testing.assert_array_equal(a, b)
    first = images(other)[0]
    assert np.ptp(first) == 0 and np.ptp(images(own)[0]) > 0
