"""What a person looks at in a run folder: the paper's figures, two-view GIFs, punches that play
at the capture's speed (checked through the independent BVH parser ``bvhio``), and
``report.html`` rendered in headless Chromium; ``jaxlrl render`` rebuilds all of it."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from jaxlrl import motion
from jaxlrl import pipeline as P
from jaxlrl.cli import main
from jaxlrl.motion.export import bvh_export_scale
from jaxlrl.pipeline.metrics import joint_step, pose_steps

SMALL_DEMO = [
    "--variations",
    "3",
    "--fit-iters",
    "10",
    "--grid",
    "24",
    "20",
    "--max-move-step",  # a 24 x 20 grid on a 10-iteration fit: moves of many frame steps
    "none",
    "--seeds",
    "3",
    "--episodes",
    "40",
]
FIGURES = ("fig2_3", "fig5", "fig6", "fig7")
TASKS = ("a", "b", "c", "d")


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    out = tmp_path_factory.mktemp("outputs") / "demo"
    assert main(["demo", "--out", str(out), "--json", *SMALL_DEMO]) == 0
    return out


@pytest.fixture(scope="module")
def rendered(demo):
    out = demo.parent / "rendered"
    assert main(["render", str(demo), "--out", str(out)]) == 0
    return out


def test_demo_writes_the_paper_figures_and_two_view_gifs(demo):
    for name in FIGURES:
        with Image.open(demo / "figures" / f"{name}.png") as im:
            assert min(im.size) > 300, name
    bvh_frames = {}
    for t in TASKS:
        text = (demo / "exports" / f"punch_{t}.bvh").read_text()
        bvh_frames[t] = int(text.split("Frames:")[1].split()[0])
        amc = motion.load_amc(
            demo / "exports" / f"punch_{t}.amc", P.load_run(demo).dataset.skeleton
        )
        with Image.open(demo / "animations" / f"punch_{t}.gif") as gif:
            # the GIF plays the exported frames (AMC = BVH = GIF), two views side by side
            assert gif.n_frames == bvh_frames[t] == len(amc)
            assert gif.size[0] > gif.size[1]
    s = json.loads((demo / "summary.json").read_text())
    assert [p["frames"] for p in s["punches"]] == [bvh_frames[t] for t in TASKS]
    r = s["reach"]
    assert r["threshold_z"] == 15.0 and (r["frame"], r["units"]) == ("root", "inch")
    assert 0 <= r["confident_states_past"] <= r["confident_states"] <= r["grid_states"]
    assert (demo / "compare").is_dir()  # fig2_3's models, for render


def test_first_gif_frame_already_shows_target_and_obstacle(demo):
    with Image.open(demo / "animations" / "punch_a.gif") as gif:
        first = np.asarray(gif.convert("RGB"), float)
    green = (first[..., 1] > first[..., 0] + 25) & (first[..., 1] > first[..., 2] + 25)
    red = (first[..., 0] > 150) & (first[..., 1] < 100) & (first[..., 2] < 100)
    assert green.sum() > 50 and red.sum() > 50  # task (a): a target and an obstacle


def _bone_starts(sk, X):
    par = np.array(sk.parents)
    return np.concatenate([X[:, :1], X[:, par[1:]]], axis=1)


def test_exported_bvh_plays_at_the_capture_speed_through_bvhio(demo):
    import bvhio

    ds = P.load_run(demo).dataset
    sk = ds.skeleton
    # the data's median frame step, measured on the joints a BVH places (bone starts), in the
    # export's unit (inches for an ASF rig: jaxlrl.motion.export)
    scale = bvh_export_scale(sk)
    bones = _bone_starts(sk, motion.fk_numpy(sk, ds.Y))
    data_step = scale * joint_step(bones, np.asarray(ds.seq_starts))
    for t in TASKS:
        path = demo / "exports" / f"punch_{t}.bvh"
        container = bvhio.readAsBvh(str(path))
        assert container.FrameCount >= 20, t
        assert container.FrameTime == pytest.approx(1.0 / ds.fps)
        root = bvhio.readAsHierarchy(str(path))
        joints = [root] + [root.filter(n)[0] for n in sk.joint_names[1:]]
        X = np.zeros((container.FrameCount, len(joints), 3))
        for f in range(container.FrameCount):
            root.loadPose(f)
            X[f] = [list(j.PositionWorld) for j in joints]
        steps = pose_steps(X)
        assert steps.max() <= 2.0 * data_step, (t, steps.max() / data_step)
        moving = steps[steps > 1e-9]
        assert 0.5 * data_step <= np.median(moving) <= 1.05 * data_step, t
        # bvhio reads back the joint positions of the poses in the AMC export
        amc = motion.load_amc(demo / "exports" / f"punch_{t}.amc", sk)
        np.testing.assert_allclose(
            X, scale * _bone_starts(sk, motion.fk_numpy(sk, amc)), atol=2e-3 * scale
        )


class _Page(HTMLParser):
    """The images, their recorded natural sizes and the keyed number cells of a page."""

    def __init__(self):
        super().__init__()
        self.imgs, self.cells, self.body = [], {}, {}
        self._key = None

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "img":
            self.imgs.append(a)
        elif tag == "body":
            self.body = a
        elif tag == "td" and "data-key" in a:
            self._key = a["data-key"]
            self.cells[self._key] = ""

    def handle_data(self, data):
        if self._key is not None:
            self.cells[self._key] += data

    def handle_endtag(self, tag):
        if tag == "td":
            self._key = None


def _lookup(summary: dict, key: str):
    v = summary
    for part in key.split("."):
        v = v[int(part)] if isinstance(v, list) else v[part]
    return v


def _chromium() -> str:
    exe = shutil.which("chromium") or shutil.which("chromium-browser")
    if exe is None:
        if os.environ.get("JAXLRL_REQUIRE_BROWSER"):
            pytest.fail("chromium is not installed (.ci/run installs the Debian package)")
        pytest.skip("chromium is not installed (.ci/run installs it)")
    return exe


def _render_page(report: Path) -> _Page:
    proc = subprocess.run(
        [
            _chromium(),
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-dev-shm-usage",
            "--virtual-time-budget=20000",
            "--dump-dom",
            report.resolve().as_uri(),
        ],
        capture_output=True,
        text=True,
        timeout=180,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    page = _Page()
    page.feed(proc.stdout)
    return page


def _check_report(folder: Path, n_images: int, numbers: str = "summary.json"):
    report = folder / "report.html"
    text = report.read_text()
    assert "http://" not in text and "https://" not in text  # nothing outside the file
    page = _render_page(report)
    assert len(page.imgs) == n_images
    assert all(i["src"].startswith("data:image/") for i in page.imgs)
    # the page's own script recorded every image's natural size once loaded
    assert page.body.get("data-images-loaded") == str(n_images)
    for i in page.imgs:
        assert int(i["data-natural-width"]) > 0 and int(i["data-natural-height"]) > 0, i["alt"]
    summary = json.loads((folder / numbers).read_text())
    assert page.cells
    for key, shown in page.cells.items():
        want = _lookup(summary, key)
        if want is None:
            assert shown == "—", key
        elif isinstance(want, bool):
            assert shown == str(want).lower(), key
        else:
            assert float(shown) == pytest.approx(want, rel=5e-4, abs=1e-12), key
    return page


def test_report_opens_in_headless_chromium_with_every_figure_and_the_summary(demo):
    # 4 figures + a frame strip per task + a GIF per task
    page = _check_report(demo, len(FIGURES) + 2 * len(TASKS))
    assert {k.split(".")[0] for k in page.cells} >= {"tasks", "punches", "reach", "wall_s"}
    assert sum(k.endswith(".success_rate") for k in page.cells) == len(TASKS)


def _recomputed_success_rates(run: Path, shift=(0.0, 0.0, 0.0)) -> list[float]:
    """Each task's success rate from the saved greedy paths and the task boxes alone: the
    last state of every learner's path, its grid pose through forward kinematics, the left
    fist in inches from the pelvis, inside the target box (moved by ``shift`` inches) or not
    (not from summary.json)."""
    from jaxlrl import rl

    spec = json.loads((run / "config.json").read_text())["tasks"]
    assert (spec["frame"], spec["units"], spec["offset"]) == ("root", "inch", [0.0, 0.0, 0.0])
    batch = rl.load_policy(run / "policy")[0]
    loaded = P.load_run(run)
    sk = loaded.dataset.skeleton
    joints = motion.fk_numpy(sk, np.asarray(loaded.grid.mean_pose))  # [S, J, 3]
    fist = joints[:, motion.effector_index(sk, "left_fist")] - joints[:, 0]
    fist = fist / sk.length_unit  # data units -> inches
    path, length = np.asarray(batch.path), np.asarray(batch.path_len)
    rates = []
    for t, task in enumerate(spec["task"]):
        lo, hi = (np.asarray(task["target"][k]) + np.asarray(shift) for k in ("min", "max"))
        ends = [path[b, length[b] - 1] for b in np.flatnonzero(np.asarray(batch.task_index) == t)]
        assert len(ends) == spec["seeds"]
        rates.append(float(np.mean([np.all((fist[e] >= lo) & (fist[e] <= hi)) for e in ends])))
    return rates


def test_report_success_rates_equal_an_independent_recomputation(demo):
    rates = _recomputed_success_rates(demo)
    assert sum(rates) > 0  # the learners reach
    # positive control: the same recomputation against boxes moved 50 inches finds no success
    assert _recomputed_success_rates(demo, shift=(50.0, 0.0, 0.0)) == [0.0] * len(rates)
    page = _Page()
    page.feed((demo / "report.html").read_text())  # the numbers the page shows
    summary = json.loads((demo / "summary.json").read_text())
    for t, rate in enumerate(rates):
        assert summary["tasks"][t]["success_rate"] == pytest.approx(rate, abs=1e-12), t
        assert float(page.cells[f"tasks.{t}.success_rate"]) == pytest.approx(rate, abs=5e-4), t


def test_render_rebuilds_figures_gifs_exports_and_report(demo, rendered):
    for name in FIGURES:
        assert (rendered / "figures" / f"{name}.png").stat().st_size > 10_000, name
    for t in TASKS:
        assert (rendered / "animations" / f"punch_{t}.gif").is_file()
        for ext in ("amc", "bvh"):  # the same frames from the checkpoints
            a = (demo / "exports" / f"punch_{t}.{ext}").read_bytes()
            assert (rendered / "exports" / f"punch_{t}.{ext}").read_bytes() == a
    _check_report(rendered, len(FIGURES) + 2 * len(TASKS))


def test_fit_folder_gets_a_report_too(tmp_path):
    out = tmp_path / "fit"
    args = ["fit", "--synthetic", "--variations", "2", "--frames", "20", "--iters", "5"]
    assert main([*args, "--out", str(out), "--json"]) == 0
    page = _check_report(out, 1, numbers="fit.json")  # the latent map
    assert {"objective", "trustworthiness", "continuity"} <= set(page.cells)
