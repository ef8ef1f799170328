"""Root handling and punch segmentation on CMU subject 13."""

import dataclasses

import numpy as np
import pytest

from jaxlrl.errors import JaxlrlError
from jaxlrl.motion import (
    SegmentConfig,
    count_punches,
    fk_numpy,
    from_body_frame,
    load_amc,
    load_asf,
    load_cmu_punches,
    punch_signals,
    punches_dataset,
    resample,
    root_heading,
    segment_punches,
    segment_report,
    to_body_frame,
    unwrap_root,
)


@pytest.fixture(scope="module")
def sk(cmu_path):
    return load_asf(cmu_path / "13.asf")


@pytest.fixture(scope="module")
def take(cmu_path, sk):
    return unwrap_root(sk, load_amc(cmu_path / "13_17.amc", sk))


@pytest.fixture(scope="module")
def cmu_ds(cmu_path):
    return load_cmu_punches(cmu_path / "13.asf", [cmu_path / "13_17.amc", cmu_path / "13_18.amc"])


def test_unwrap_removes_jumps(sk, take):
    r = [sk.channel_index(f"root.r{a}") for a in "xyz"]
    assert np.abs(np.diff(take[:, r], axis=0)).max() < 90.0


def test_body_frame_roundtrip(sk, take):
    seq = take[2000:2200]
    body, frame = to_body_frame(sk, seq)
    assert body[0, sk.channel_index("root.tx")] == pytest.approx(0.0, abs=1e-12)
    assert body[0, sk.channel_index("root.tz")] == pytest.approx(0.0, abs=1e-12)
    assert body[0, sk.channel_index("root.ty")] == seq[0, sk.channel_index("root.ty")]
    h = root_heading(sk, body)
    assert abs(np.arctan2(np.sin(h).mean(), np.cos(h).mean())) < 1e-9  # faces +z on average
    np.testing.assert_allclose(
        fk_numpy(sk, from_body_frame(sk, body, frame)), fk_numpy(sk, seq), atol=1e-9
    )
    # heading of the first frame
    body1, _ = to_body_frame(sk, seq, heading="first")
    assert abs(root_heading(sk, body1[:1])[0]) < 1e-9


def test_resample():
    x = np.linspace(0, 1, 121)[:, None] * np.array([[1.0, 2.0]])
    y = resample(x, 120.0, 30.0)
    assert y.shape == (31, 2)
    np.testing.assert_allclose(y, x[::4], atol=1e-12)


def test_segment_13_17(sk, take):
    sig = punch_signals(sk, take, 120.0)
    punches = segment_punches(sk, take, 120.0, take="13_17", signals=sig)
    counts = count_punches(punches)
    n_left, n_right = sum(counts["left"].values()), sum(counts["right"].values())
    assert 3 <= n_left <= 10 and 6 <= n_right <= 16  # README: ~4 left, ~9 right
    for p in punches:
        assert p.start < p.peak < p.end and 20 <= p.end - p.start <= 150
        assert sig[p.hand]["ext"][p.peak] > sig[p.hand]["ext"][p.start] + 0.2
        assert p.take == "13_17" and p.height in ("high", "middle", "low")


def test_load_cmu_punches(cmu_ds):
    ds = cmu_ds
    assert ds.n_sequences >= 15 and ds.fps == 30.0 and ds.Y.shape[1] == 62
    assert all(l["hand"] == "left" for l in ds.labels)  # right punches mirrored
    assert any(l["mirrored"] for l in ds.labels) and any(not l["mirrored"] for l in ds.labels)
    assert np.all(ds.seq_lengths >= 5) and np.all(np.isfinite(ds.Y))
    starts = ds.seq_starts
    tx, tz = ds.skeleton.channel_index("root.tx"), ds.skeleton.channel_index("root.tz")
    np.testing.assert_allclose(ds.Y[starts][:, [tx, tz]], 0.0, atol=1e-9)
    # mirrored right punches: the LEFT fist is now the one extended forward
    X = fk_numpy(ds.skeleton, ds.Y)
    sh, fi = ds.skeleton.joint_index("lclavicle"), ds.skeleton.joint_index("lhand")
    arm = sum(ds.skeleton.bone(n).length for n in ("lhumerus", "lradius", "lwrist", "lhand"))
    for s, n in zip(starts, ds.seq_lengths):
        ext = np.linalg.norm(X[s : s + n, fi] - X[s : s + n, sh], axis=1)
        assert ext.max() > 0.7 * arm
    # world poses are restored
    w = ds.world_sequence(0)
    assert w.shape == ds.sequences()[0].shape


def _turn_root(sk, poses, theta, *, move=True):
    """The take with its root turned about the vertical by ``theta [N]`` (radians) at each
    frame: R' = Ry(θ)·R and (``move``) x' = o + Ry(θ)·(x − o) about the first frame's ground
    point o (the whole body turns), else x' = x (only the pelvis and what hangs on it)."""
    from jaxlrl.motion.root import root_angles, root_channels, root_matrices

    t, r = root_channels(sk)
    c, s = np.cos(theta), np.sin(theta)
    Ry = np.zeros((len(theta), 3, 3))
    Ry[:, 0, 0], Ry[:, 0, 2], Ry[:, 1, 1], Ry[:, 2, 0], Ry[:, 2, 2] = c, s, 1.0, -s, c
    out = np.array(poses)
    R = Ry @ root_matrices(sk, poses)
    out[:, r] = np.rad2deg(np.unwrap(root_angles(sk.root_axis, R), axis=0))
    if move:
        o = np.array([poses[0, t[0]], 0.0, poses[0, t[2]]])
        out[:, t] = o + np.einsum("nij,nj->ni", Ry, poses[:, t] - o)
    return out


def test_punches_hold_through_a_turning_stance(sk, take):
    """13_17 with its whole body turning one and a half times about the vertical through the
    take: the same punches (hand, cut, peak, height), their reach measured in the body's frame
    of each moment; measured in one fixed frame (the first frame's heading) most are lost."""
    theta = np.linspace(0.0, 3 * np.pi, len(take))
    turned = _turn_root(sk, take, theta)
    X0, X1 = fk_numpy(sk, take), fk_numpy(sk, turned)
    assert np.ptp(root_heading(sk, turned) - root_heading(sk, take)) > np.pi  # it does turn
    from jaxlrl.motion import turn_heading  # the library's (generality captures): the same

    np.testing.assert_allclose(fk_numpy(sk, turn_heading(sk, take, theta)), X1, atol=1e-8)
    # the body is the same up to the turn
    rel0, rel1 = X0 - X0[:, :1], X1 - X1[:, :1]
    np.testing.assert_allclose(
        np.linalg.norm(rel1, axis=-1), np.linalg.norm(rel0, axis=-1), atol=1e-8
    )
    ref = segment_punches(sk, take, 120.0)
    got = segment_punches(sk, turned, 120.0)
    assert len(ref) >= 10 and got == ref
    # the fixed-frame reading: reach along the first frame's facing loses many strikes
    from jaxlrl.motion import SegmentConfig
    from jaxlrl.motion.rig import arm_length, effector_index, shoulder_joint

    h0 = root_heading(sk, turned[:1])[0]
    ahead = np.array([np.sin(h0), 0.0, np.cos(h0)])
    lost = 0
    for p in ref:
        d = (
            X1[p.peak, effector_index(sk, f"{p.hand}_fist")]
            - X1[p.peak, shoulder_joint(sk, p.hand)]
        )
        lost += d @ ahead / arm_length(sk, p.hand) < SegmentConfig().fwd_threshold
    assert lost >= len(ref) // 3


def test_a_bladed_pelvis_under_square_shoulders_still_punches(sk, take):
    """The pelvis turned 60° away while the upper body keeps its pose in the world (the
    lower back counter-turns): reach along the pelvis alone loses strikes, the body's frame
    (pelvis or shoulders facing, SegmentConfig.facing="either") keeps every one."""
    from scipy.spatial.transform import Rotation

    from jaxlrl.motion import SegmentConfig, fk_tables
    from jaxlrl.motion.root import root_matrices

    seq = take[:4000]
    twist = np.full(len(seq), np.deg2rad(60.0))
    turned = _turn_root(sk, seq, twist, move=False)
    # lower back: L' = R'^T R L so that every bone above it keeps its world rotation
    tab = fk_tables(sk)
    j = sk.joint_index("lowerback")
    cols = [sk.channel_index(f"lowerback.r{a}") for a in "xyz"]
    C, Ci = tab.C[j], tab.Cinv[j]
    M = Rotation.from_euler("xyz", np.deg2rad(seq[:, cols])).as_matrix()
    L = C @ M @ Ci
    R, R2 = root_matrices(sk, seq), root_matrices(sk, turned)
    L2 = np.transpose(R2, (0, 2, 1)) @ R @ L
    turned[:, cols] = np.rad2deg(Rotation.from_matrix(Ci @ L2 @ C).as_euler("xyz"))
    X0, X1 = fk_numpy(sk, seq), fk_numpy(sk, turned)
    up = [sk.joint_index(n) for n in ("lhand", "rhand", "lclavicle", "rclavicle", "head")]
    np.testing.assert_allclose(X1[:, up], X0[:, up], atol=1e-6)  # arms and head unchanged
    ref = segment_punches(sk, seq, 120.0)
    pelvis = segment_punches(sk, turned, 120.0, cfg=SegmentConfig(facing="pelvis"))
    body = segment_punches(sk, turned, 120.0)
    assert len(pelvis) < len(ref)
    assert [(p.hand, p.peak) for p in body] == [(p.hand, p.peak) for p in ref]


def test_a_held_pose_is_one_candidate_and_a_take_without_punches_says_why(sk, take):
    """A take ending on its fullest pose held for half a second (as a planned punch's
    export ends) reports that flat top as one candidate peak, not one per frame; a take
    whose peaks are all rejected names the takes and the fullest extension."""
    sig = punch_signals(sk, take, 120.0)
    t = int(np.argmax(sig["left"]["ext"][:1500]))
    held = np.concatenate([take[t - 60 : t + 1], np.repeat(take[t : t + 1], 60, axis=0)])
    _, seen = segment_report(sk, held, 120.0, take="held")
    at_top = [c for c in seen if c.hand == "left" and c.peak >= 60]
    assert len(at_top) == 1 and 60 <= at_top[0].peak <= 62  # the signals are smoothed
    strict = dataclasses.replace(SegmentConfig(), ext_threshold=2.0)  # nothing extends that far
    with pytest.raises(JaxlrlError) as err:
        punches_dataset(sk, [("13_17", take, 120.0)], cfg=strict, file="13_17.amc")
    msg = err.value.message
    assert "(13_17)" in msg and "candidate peak(s), all rejected" in msg
    assert "extension >= 2" in msg and "jaxlrl inspect" in msg
