"""BVH as fitting input: a CMU 13 take re-rigged (Mixamo-style names, centimetres, ZXY
channel order, 60 fps) by this file's own writer gives the same FK, the same punches, a
model that plans and exports, and a BVH-out round trip in the same rig."""

from __future__ import annotations

import json
import pickle
import sys
from pathlib import Path

import numpy as np
import pytest

from jaxlrl.cli import main
from jaxlrl.errors import JaxlrlError
from jaxlrl.motion import (
    fk_numpy,
    load_amc,
    load_asf,
    load_bvh,
    load_bvh_rig,
    save_bvh,
)

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "experiments"))
from _rerig import CM as _CM  # noqa: E402
from _rerig import write_rerigged_bvh  # noqa: E402


@pytest.fixture(scope="module")
def cmu(cmu_path):
    sk = load_asf(cmu_path / "13.asf")
    return sk, load_amc(cmu_path / "13_17.amc", sk)


@pytest.fixture(scope="module")
def rerigged(cmu, tmp_path_factory):
    """13_17 as the other rig (whole take, 60 fps), and the CMU poses of its frames."""
    sk, Y = cmu
    path = tmp_path_factory.mktemp("rig") / "13_17.bvh"
    return path, write_rerigged_bvh(path, sk, Y)


def _cmu_points_in(sk, rig_sk):
    """For every CMU joint (a bone end), the rig joint at the same rest point."""
    from jaxlrl.motion import rest_positions

    rc, rb = rest_positions(sk) * _CM, rest_positions(rig_sk)
    d = np.linalg.norm(rc[:, None] - rb[None], axis=-1)
    assert d.min(axis=1).max() < 1e-6  # every CMU point exists in the rig
    return d.argmin(axis=1)


def test_rig_skeleton_fk_equals_cmu_fk(cmu, rerigged):
    sk, _ = cmu
    path, Y60 = rerigged
    take = load_bvh_rig(path)
    rig = take.skeleton
    assert take.fps == pytest.approx(60.0) and take.poses.shape == (len(Y60), 6 + 30 * 3)
    assert rig.source_format == "bvh" and rig.unit == "cm" and "inferred" in rig.unit_source
    assert rig.length_unit == pytest.approx(2.54) and rig.to_metres(100.0) == pytest.approx(1.0)
    assert rig.effectors == ("mixamorig:LeftHandIndex1", "mixamorig:RightHandIndex1")
    assert rig.forward == (0.0, 0.0, 1.0)
    assert rig.channel_names[3:9] == (
        "root.rz",
        "root.rx",
        "root.ry",
        "mixamorig:LeftHipJoint.rz",
        "mixamorig:LeftHipJoint.rx",
        "mixamorig:LeftHipJoint.ry",
    )
    frames = slice(None, None, 40)
    X_cmu = fk_numpy(sk, Y60[frames]) * _CM
    X_rig = fk_numpy(rig, take.poses[frames])[:, _cmu_points_in(sk, rig)]
    np.testing.assert_allclose(X_rig, X_cmu, atol=1e-6 * 100)  # 1e-6 m, in cm
    # the fist, the shoulder and the arm chain are the same points as on CMU
    from jaxlrl.motion import arm_chain, effector_index, rest_positions
    from jaxlrl.motion.rig import arm_length, shoulder_joint

    rc, rb = rest_positions(sk) * _CM, rest_positions(rig)

    def same_point(j_rig, j_cmu):
        np.testing.assert_allclose(rb[j_rig], rc[j_cmu], atol=1e-6)

    same_point(effector_index(rig, "left_fist"), sk.joint_index("lhand"))
    same_point(effector_index(rig, "right_fist"), sk.joint_index("rhand"))
    same_point(shoulder_joint(rig, "right"), sk.joint_index("rclavicle"))
    assert arm_length(rig, "left") == pytest.approx(arm_length(sk, "left") * _CM)
    chain_rig, chain_cmu = arm_chain(rig, "left"), arm_chain(sk, "left")
    for a, b in zip(chain_rig[-len(chain_cmu) :], chain_cmu):
        same_point(a, b)
    # the rig's chain starts one joint higher (its Spine2 sits at CMU's thorax start)
    assert len(chain_rig) == len(chain_cmu) + 1


def _inspect(capsys, *args):
    assert main(["inspect", *args, "--json"]) == 0
    return json.loads(capsys.readouterr().out)


def test_inspect_bvh_lists_the_cmu_punches(capsys, cmu, cmu_path, rerigged):
    from jaxlrl.motion import SegmentConfig, punch_signals, unwrap_root

    sk, Y = cmu
    path, Y60 = rerigged
    ref = _inspect(capsys, "--asf", str(cmu_path / "13.asf"), "--amc", str(cmu_path / "13_17.amc"))
    got = _inspect(capsys, "--bvh", str(path))
    assert got["frames"] == {"13_17": len(Y60)} and len(got["channels"]) == 96
    assert got["skeleton"]["unit"] == "cm" and got["skeleton"]["format"] == "bvh"
    assert any("inferred from the standing height" in n for n in got["notes"])
    assert got["skeleton"]["effectors"]["left"] == "mixamorig:LeftHandIndex1"
    assert len(ref["punches"]) >= 15 and len(got["punches"]) == len(ref["punches"])
    cfg = SegmentConfig()
    sig = punch_signals(sk, unwrap_root(sk, Y), 120.0)
    pelvis_med = np.median(sig["pelvis"])
    differ = 0
    for a, b in zip(ref["punches"], got["punches"]):
        assert a["hand"] == b["hand"]
        for k in ("start", "end", "peak"):  # 120 -> 60 fps: half the frame index
            assert abs(a[k] / 2 - b[k]) <= 2.0, (k, a, b)
        # a height label is a threshold on a continuous reading at the strike frame, which
        # moves by up to half a 60 fps frame: where the CMU reading is not within that
        # reach (0.03 arm lengths, 0.5% pelvis drop) of a threshold, the labels agree
        h = sig[a["hand"]]["height"][a["peak"]]
        drop = sig["pelvis"][a["peak"]] / pelvis_med
        near = (
            min(abs(h - cfg.high_min), abs(h - cfg.low_max)) < 0.03
            or abs(drop - (1 - cfg.crouch_drop)) < 0.005
        )
        if a["height"] != b["height"]:
            assert near, (a, b, h, drop)
            differ += 1
    assert differ <= 1  # measured: 1 of 17 (a crouched punch at 0.115 arm lengths, 89.96%)
    # the per-take report: every punch is an accepted candidate, the rest have a reason
    cands = got["takes"][0]["candidates"]
    assert sum(c["accepted"] for c in cands) == len(got["punches"])
    assert all(c["reason"] for c in cands if not c["accepted"])


def test_fit_plan_render_on_a_bvh_rig(capsys, cmu, tmp_path):
    sk, Y = cmu
    bvh = tmp_path / "short.bvh"
    write_rerigged_bvh(bvh, sk, Y[:1400])  # 700 frames at 60 fps: a few punches
    fit = tmp_path / "fit"
    args = ["fit", "--bvh", str(bvh), "--units", "cm", "--effector", "mixamorig:LeftHand"]
    assert main([*args, "--out", str(fit), "--iters", "3", "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert np.isfinite(res["objective"]) and res["d"] == 96
    tasks = tmp_path / "tasks.json"
    box = {"min": [-2, 12, 18], "max": [0, 15, 23]}  # the paper's (b), inches from the root
    tasks.write_text(
        json.dumps(
            {"seeds": 4, "learner": {"episodes": 150}, "task": [{"name": "b", "target": box}]}
        )
    )
    out = tmp_path / "plan"
    plan = ["plan", "--model", str(fit), "--tasks", str(tasks), "--out", str(out)]
    assert main([*plan, "--grid", "20", "16", "--no-animate", "--json"]) == 0
    capsys.readouterr()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["exports"] == ["exports/punch_b.bvh"]
    # figures of merit: the learners reach the box and the best one attains the exact optimum
    (b,) = summary["tasks"]
    assert b["optimal_return"] > 0 and b["success_rate"] >= 0.75, b
    assert b["return_ratio"] >= 0.99 and b["path_length"] >= 1, b
    # BVH out: the source hierarchy and channel order, read back by the independent parser
    src, _, _ = load_bvh(bvh)
    back, P, fps = load_bvh(out / "exports/punch_b.bvh")
    assert back.names == src.names and back.channels == src.channels
    np.testing.assert_allclose(back.offsets, src.offsets, atol=1e-9)
    rig = load_bvh_rig(bvh).skeleton
    X = fk_numpy(rig, P)
    pos = back.positions(P)
    names = rig.joint_names
    idx = [0] + [names.index(n) for n in back.names[1:]]
    np.testing.assert_allclose(pos[:, : len(back.names)], X[:, idx], atol=1e-6)
    r = tmp_path / "render"
    assert main(["render", str(out), "--out", str(r), "--no-animate"]) == 0
    assert (r / "report.html").is_file()


def test_bvh_out_round_trip(rerigged, tmp_path):
    path, _ = rerigged
    take = load_bvh_rig(path)
    rig, P = take.skeleton, take.poses[::100]
    out = tmp_path / "out.bvh"
    save_bvh(out, rig, P, fps=take.fps)
    again = load_bvh_rig(out)
    assert again.skeleton.channel_names == rig.channel_names
    assert [b.name for b in again.skeleton.bones] == [b.name for b in rig.bones]
    from jaxlrl.motion import rest_positions

    np.testing.assert_allclose(rest_positions(again.skeleton), rest_positions(rig), atol=1e-9)
    np.testing.assert_allclose(again.poses, P, atol=1e-9)
    bsk, Q, _ = load_bvh(out)  # the independent (NumPy) FK of the parser
    X = fk_numpy(rig, P)
    idx = [0] + [rig.joint_names.index(n) for n in bsk.names[1:]]
    np.testing.assert_allclose(bsk.positions(Q)[:, : len(idx)], X[:, idx], atol=1e-6)


def test_checkpointed_skeleton_round_trip_and_old_dicts(rerigged, cmu):
    from jaxlrl.motion import skeleton_from_dict, skeleton_to_dict

    rig = load_bvh_rig(rerigged[0]).skeleton
    assert skeleton_from_dict(json.loads(json.dumps(skeleton_to_dict(rig)))) == rig
    hash(rig)
    assert pickle.loads(pickle.dumps(rig)) == rig
    old = skeleton_to_dict(cmu[0])  # a checkpoint written before BVH input
    keys = ("source_format", "unit", "unit_source", "root_name", "effectors", "forward", "up")
    for k in (*keys, "world"):
        old.pop(k)
    for b in old["bones"]:
        b.pop("rot_order"), b.pop("kind")
    assert skeleton_from_dict(old) == cmu[0]


def _text(rerigged) -> str:
    return rerigged[0].read_text()


def _err(tmp_path, text, **kw) -> JaxlrlError:
    p = tmp_path / "bad.bvh"
    p.write_text(text)
    with pytest.raises(JaxlrlError) as e:
        load_bvh_rig(p, **kw)
    assert "bad.bvh" in str(e.value)
    return e.value


def test_bad_bvh_input_names_file_line_field(rerigged, tmp_path):
    text = _text(rerigged)
    lines = text.splitlines()
    k = next(i for i, l in enumerate(lines) if "CHANNELS 3" in l)
    bad = lines.copy()
    bad[k] = bad[k].replace("Yrotation", "Yrot")
    e = _err(tmp_path, "\n".join(bad))
    assert e.line == k + 1 and "unknown channel 'Yrot'" in e.message
    m = lines.index("MOTION") + 5
    bad = lines.copy()
    bad[m] = bad[m] + " 0.5"
    e = _err(tmp_path, "\n".join(bad))
    assert e.line == m + 1 and "expected 96 values" in e.message and e.field == "frame 2"
    bad = lines.copy()
    bad[k] = bad[k].replace("Zrotation Xrotation Yrotation", "Xposition Xrotation Yrotation")
    e = _err(tmp_path, "\n".join(bad))
    joint = max(i for i in range(k) if lines[i].strip().startswith("JOINT"))
    assert "position channels" in e.message and e.line == joint + 1
    assert e.field == lines[joint].split()[1]


def test_missing_effector_names_what_was_tried(rerigged, tmp_path):
    text = _text(rerigged)
    e = _err(tmp_path, text.replace("Left", "Port").replace("Right", "Starboard"))
    assert "no left fist joint found" in e.message
    assert (
        "mixamorig:LeftHand" in e.message and "hand_l" in e.message and "LeftShoulder" in e.message
    )
    e = _err(tmp_path, text, effector="LeftMitt")
    assert "no joint named 'LeftMitt'" in e.message and "mixamorig:LeftHand" in e.message
    # no fist name, but a shoulder: the end of the longest chain below it
    p = tmp_path / "mitt.bvh"
    p.write_text(text.replace("LeftHand", "LeftMitt").replace("RightHand", "RightMitt"))
    rig = load_bvh_rig(p).skeleton
    assert rig.effectors[0].startswith("mixamorig:LeftMitt") and rig.effectors[0].endswith("@end")


def test_declared_units_and_a_unit_that_cannot_be_inferred(rerigged, tmp_path):
    rig = load_bvh_rig(rerigged[0], units="m").skeleton
    assert rig.unit == "m" and rig.unit_source == "declared (--units)"
    assert rig.to_metres(1.0) == pytest.approx(1.0)
    text = _text(rerigged)
    import re

    tiny = re.sub(
        r"OFFSET (\S+) (\S+) (\S+)",
        lambda m: "OFFSET " + " ".join(str(float(v) * 1e-3) for v in m.groups()),
        text,
    )
    e = _err(tmp_path, tiny)
    assert "cannot infer the length unit" in e.message and e.field == "--units"


def test_z_up_rig_is_turned_upright_and_back(cmu, rerigged, tmp_path):
    sk, Y = cmu
    path_y, _ = rerigged
    path_z = tmp_path / "z_up.bvh"
    write_rerigged_bvh(path_z, sk, Y[:1200], z_up=True)
    ty, tz = load_bvh_rig(path_y), load_bvh_rig(path_z)
    assert tz.skeleton.up == (0.0, 0.0, 1.0) and tz.skeleton.forward == (0.0, -1.0, 0.0)
    assert any("up +z (detected" in n and "facing -y" in n for n in tz.notes)
    # stored upright: the same y-up world (and the same punches) as the y-up file
    n = len(tz.poses)
    np.testing.assert_allclose(
        fk_numpy(tz.skeleton, tz.poses), fk_numpy(ty.skeleton, ty.poses[:n]), atol=1e-6
    )
    from jaxlrl.motion import segment_punches, unwrap_root

    def found(t):
        ps = segment_punches(t.skeleton, unwrap_root(t.skeleton, t.poses[:n]), t.fps)
        return [(p.hand, p.height, p.start, p.end) for p in ps]

    assert found(tz) == found(ty) and len(found(tz)) >= 3
    # declared axes agree with the detected ones; contradictory ones are refused
    assert load_bvh_rig(path_z, up="+z", facing="-y").skeleton.world == tz.skeleton.world
    with pytest.raises(JaxlrlError, match="perpendicular"):
        load_bvh_rig(path_z, up="+z", facing="+z")
    # exported back in the file's z-up world: the independent parser sees the file's joints
    out = tmp_path / "back.bvh"
    save_bvh(out, tz.skeleton, tz.poses[::50], fps=tz.fps)
    src, P0, _ = load_bvh(path_z)
    back, P1, _ = load_bvh(out)
    np.testing.assert_allclose(back.positions(P1), src.positions(P0[::50]), atol=1e-6)
    got = _inspect_z(path_z)
    assert got["skeleton"]["up"] == [0.0, 0.0, 1.0] and len(got["punches"]) == len(found(tz))


def _inspect_z(path):
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        assert main(["inspect", "--bvh", str(path), "--up=+z", "--facing=-y", "--json"]) == 0
    return json.loads(buf.getvalue())


def test_overflowing_offsets_and_a_zero_length_arm_are_named_errors(rerigged, tmp_path):
    """Found by experiments/fuzz.py: an OFFSET too large for the kinematics (now refused by the
    parser's physical range, ±1e6, at its line), and an arm whose joints all coincide at rest
    (no shoulder to find), are JaxlrlErrors, not NumPy errors."""
    lines = _text(rerigged).splitlines()
    k = next(i for i, l in enumerate(lines) if l.strip().startswith("OFFSET"))
    bad = lines.copy()
    bad[k] = bad[k].split("OFFSET")[0] + "OFFSET 1e300 0 0"
    e = _err(tmp_path, "\n".join(bad))
    assert e.line == k + 1 and e.field == "OFFSET" and "outside the physical range" in e.message
    zero = lines.copy()
    top = next(i for i, l in enumerate(lines) if l.split()[:1] == ["JOINT"] and "LeftShoulder" in l)
    depth = 0
    for i in range(top + 1, len(lines)):  # every OFFSET of the left shoulder's subtree
        word = lines[i].split()
        depth += word.count("{") - word.count("}")
        if word[:1] == ["OFFSET"]:
            zero[i] = lines[i].split("OFFSET")[0] + "OFFSET 0 0 0"
        if depth == 0 and "}" in word:
            break
    p = tmp_path / "flat.bvh"
    p.write_text("\n".join(zero))
    with pytest.raises(JaxlrlError, match="zero length at rest"):
        load_bvh_rig(p, units="cm")
