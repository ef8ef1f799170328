"""Exports keep the source's units and frame rate, and read back joint by joint.

A punch planned on an ASF capture is written as BVH in inches at the capture's 120 fps; a
punch on a BVH rig in the rig's own unit, channel order, up axis and frame rate. Each export
is read back by the project's BVH input (``jaxlrl fit --bvh``'s loader, and the command
itself) and by the third-party parser ``bvhio``, and compared joint by joint with our FK of
the poses that were exported (resampled to the source's rate independently here).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from jaxlrl.motion import (
    fk_numpy,
    load_amc,
    load_asf,
    load_bvh_rig,
    rest_positions,
    unwrap_root,
)
from jaxlrl.motion.export import bvh_export_scale, export_poses
from jaxlrl.motion.rig import effector_index

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "experiments"))
from _rerig import UNITS, write_rerigged_bvh  # noqa: E402

#: The dataset's rate (punches are resampled to 30 fps) and a stretch of 13_17 with punches.
FPS = 30.0
FRAMES = slice(0, 1440)


@pytest.fixture(scope="module")
def cmu(cmu_path):
    sk = load_asf(cmu_path / "13.asf")
    return sk, unwrap_root(sk, load_amc(cmu_path / "13_17.amc", sk)[FRAMES])


def _resampled(poses, fps_in, fps_out):
    """Linear resampling on the output clock, written out here (not the library's)."""
    t_in = np.arange(len(poses)) / fps_in
    t_out = np.arange(int(np.floor((len(poses) - 1) / fps_in * fps_out + 1e-9)) + 1) / fps_out
    return np.stack([np.interp(t_out, t_in, c) for c in poses.T], axis=1)


def _match(ref_rest, rig_rest):
    """For every reference point, the rig joint at the same rest point."""
    d = np.linalg.norm(ref_rest[:, None] - rig_rest[None], axis=-1)
    assert d.min(axis=1).max() < 1e-6
    return d.argmin(axis=1)


def _bvhio_positions(path, joint_names, frames):
    """``[F, J, 3]`` world positions of the named joints by ``bvhio`` (file units/axes)."""
    import bvhio  # a dev dependency: missing, the test fails (never skips)

    root = bvhio.readAsHierarchy(str(path))
    out = np.zeros((len(frames), len(joint_names), 3))
    for i, f in enumerate(frames):
        root.loadPose(int(f))
        for j, name in enumerate(joint_names):
            joint = root if name == root.Name else root.filter(name)[0]
            out[i, j] = np.array(list(joint.PositionWorld))
    return out


def test_asf_capture_exports_bvh_in_inches_at_120_fps(cmu, tmp_path):
    sk, Y120 = cmu
    Y30 = _resampled(Y120, 120.0, FPS)  # a dataset's frames
    paths = export_poses(tmp_path / "punch", sk, Y30, fps=FPS, source_fps=120.0)
    assert [p.suffix for p in paths] == [".amc", ".bvh"]
    assert bvh_export_scale(sk) == pytest.approx(1 / 0.45)
    want = _resampled(Y30, FPS, 120.0)
    # the AMC: ASF data units, 120 fps
    np.testing.assert_allclose(load_amc(paths[0], sk), want, atol=1e-9)
    # the BVH read as fitting input: inches inferred, 120 fps, FK equal to ours / 0.45
    take = load_bvh_rig(paths[1])
    rig = take.skeleton
    assert take.fps == pytest.approx(120.0) and len(take.poses) == len(want)
    assert rig.unit == "inch" and "inferred" in rig.unit_source
    inch = 1.0 / sk.length_unit
    match = _match(rest_positions(sk) * inch, rest_positions(rig))
    X_ref = fk_numpy(sk, want) * inch
    X_rig = fk_numpy(rig, take.poses)[:, match]
    np.testing.assert_allclose(X_rig, X_ref, atol=1e-6)
    # the default effector is the ASF fist (the BVH hand joint's end: lfingers' joint)
    np.testing.assert_allclose(
        rest_positions(rig)[effector_index(rig, "left_fist")],
        rest_positions(sk)[sk.joint_index("lhand")] * inch,
        atol=1e-9,
    )
    # the same file by bvhio: a BVH joint is its ASF bone's start (the parent bone's end)
    frames = np.arange(0, len(want), 97)
    par = np.array(sk.parents)
    got = _bvhio_positions(paths[1], sk.joint_names, frames)
    X = fk_numpy(sk, want[frames]) * inch
    starts = np.concatenate([X[:, :1], X[:, par[1:]]], axis=1)
    np.testing.assert_allclose(got, starts, atol=2e-3)


#: The BVH rig variants the project reads: names, units, channel orders, frame rates, z-up.
RIGS = {
    "mixamo_cm_zxy_60": {"unit": "cm", "order": "ZXY", "step": 2, "fps": 120.0},
    "m_xyz_100": {"unit": "m", "order": "XYZ", "step": 1, "fps": 100.0},
    "inch_yzx_40": {"unit": "inch", "order": "YZX", "step": 3, "fps": 120.0},
    "zup_cm_zyx_60": {"unit": "cm", "order": "ZYX", "step": 2, "fps": 120.0, "z_up": True},
}


@pytest.mark.parametrize("variant", sorted(RIGS))
def test_bvh_rig_exports_in_its_own_unit_rate_and_axes(cmu, tmp_path, variant):
    sk, Y120 = cmu
    spec = dict(RIGS[variant])
    src = tmp_path / "src.bvh"
    write_rerigged_bvh(src, sk, Y120, **spec)
    take = load_bvh_rig(src)
    rig, rate = take.skeleton, take.fps
    assert rig.unit == spec["unit"]
    assert rate == pytest.approx(spec["fps"] / spec["step"], rel=1e-8)
    P30 = _resampled(take.poses, rate, FPS)
    (out,) = export_poses(tmp_path / "punch", rig, P30, fps=FPS, source_fps=rate)
    text = out.read_text()
    order = " ".join(f"{a}rotation" for a in spec["order"])
    assert f"CHANNELS 3 {order}" in text and "mixamorig:LeftHandIndex1" in text
    back = load_bvh_rig(out)
    want = _resampled(P30, FPS, rate)
    assert back.fps == pytest.approx(rate, rel=1e-12) and len(back.poses) == len(want)
    assert back.skeleton.unit == spec["unit"] and back.skeleton.channel_names == rig.channel_names
    np.testing.assert_allclose(
        fk_numpy(back.skeleton, back.poses), fk_numpy(rig, want), atol=1e-6 * UNITS[spec["unit"]]
    )
    # bvhio, in the file's own axes: the stored world is turned upright by A; undo it
    frames = np.arange(0, len(want), 53)
    named = [rig.root_name] + [b.name for b in rig.bones if b.kind == "joint"]
    idx = [0] + [rig.joint_index(n) for n in named[1:]]
    X = fk_numpy(rig, want[frames])[:, idx]
    if rig.world:
        X = X @ np.asarray(rig.world).reshape(3, 3)  # A^T x, row-wise
    got = _bvhio_positions(out, named, frames)
    np.testing.assert_allclose(got, X, atol=2e-3 * UNITS[spec["unit"]] / UNITS["inch"] + 1e-6)


def test_header_off_by_one_reads_every_row_with_a_warning(cmu, tmp_path):
    from jaxlrl.motion.bvh import BvhFrameCountWarning

    sk, Y120 = cmu
    path = tmp_path / "long.bvh"
    Y60 = write_rerigged_bvh(path, sk, Y120[:240], header_offset=-1)
    with pytest.warns(BvhFrameCountWarning, match=r"long\.bvh.*'Frames: 119' but 120 frame rows"):
        take = load_bvh_rig(path)
    assert len(take.poses) == len(Y60) == 120
    assert any("Frames: 119" in n for n in take.notes)


def test_end_site_effector_by_name(cmu, tmp_path):
    sk, Y120 = cmu
    path = tmp_path / "r.bvh"
    write_rerigged_bvh(path, sk, Y120[:240])
    take = load_bvh_rig(path, effector="mixamorig:LeftHandIndex1@end")
    rig = take.skeleton
    assert rig.effectors == ("mixamorig:LeftHandIndex1@end", "mixamorig:RightHandIndex1@end")
    # the End Site is CMU's lfingers end
    inch = 1.0 / sk.length_unit
    np.testing.assert_allclose(
        rest_positions(rig)[effector_index(rig, "left_fist")],
        rest_positions(sk)[sk.joint_index("lfingers")] * inch * 2.54,
        atol=1e-6,
    )
    # a plain joint by name: exactly that joint (the wrist here), no hand-end rule
    take = load_bvh_rig(path, effector="mixamorig:LeftHand")
    assert take.skeleton.effectors[0] == "mixamorig:LeftHand"


@pytest.mark.slow
def test_fit_bvh_reads_the_projects_own_asf_export(cmu, cmu_path, tmp_path, capsys):
    """``jaxlrl fit --bvh`` on a BVH exported from the ASF capture (refused before: 27.9
    units tall in ASF data units) reads it in inches and finds the ASF reading's punches."""
    import json

    from jaxlrl.cli import main
    from jaxlrl.motion import load_cmu_punches

    sk, Y120 = cmu
    amc, bvh = export_poses(tmp_path / "take", sk, Y120, fps=120.0)
    out = tmp_path / "fit"
    assert main(["fit", "--bvh", str(bvh), "--iters", "2", "--out", str(out), "--json"]) == 0
    res = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    ref = load_cmu_punches(cmu_path / "13.asf", [amc])
    # the same punches (frames); every BVH joint carries 3 rotation channels
    assert res["n"] == ref.n_frames and res["d"] == 6 + 3 * len(sk.bones)
