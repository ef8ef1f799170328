"""Root handling and punch segmentation on CMU subject 13."""

import numpy as np
import pytest

from jaxlrl.motion import (
    count_punches,
    fk_numpy,
    from_body_frame,
    load_amc,
    load_asf,
    load_cmu_punches,
    punch_signals,
    resample,
    root_heading,
    segment_punches,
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
