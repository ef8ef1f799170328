"""The embedded procedural punching dataset."""

import numpy as np
import pytest

from jaxlrl.motion import default_skeleton, fk_numpy, make_punching_dataset, mirror_poses


@pytest.fixture(scope="module")
def ds():
    return make_punching_dataset(seed=0)


@pytest.fixture(scope="module")
def X(ds):
    return fk_numpy(ds.skeleton, ds.Y)


def test_shapes(ds):
    assert ds.Y.shape[1] == 62 and 1000 <= ds.n_frames <= 1400 and ds.n_sequences == 30
    assert ds.fps == 30.0 and ds.channel_names == default_skeleton().channel_names
    assert [l["pattern"] for l in ds.labels] == ["high"] * 10 + ["middle"] * 10 + ["low"] * 10
    assert all(l["hand"] == "left" and not l["mirrored"] for l in ds.labels)
    assert np.all((ds.seq_lengths >= 36) & (ds.seq_lengths <= 44))


def test_deterministic(ds):
    again = make_punching_dataset(seed=0)
    np.testing.assert_array_equal(again.Y, ds.Y)
    assert not np.array_equal(make_punching_dataset(seed=1).Y, ds.Y)


def test_joint_limits(ds):
    lim = ds.skeleton.channel_limits
    assert np.all(lim[:, 0] - 1e-9 <= ds.Y) and np.all(lim[:, 1] + 1e-9 >= ds.Y)


def test_fist_reaches_forward(ds, X):
    sk = ds.skeleton
    fist, shoulder = sk.joint_index("lhand"), sk.joint_index("lclavicle")
    arm = sum(sk.bone(n).length for n in ("lhumerus", "lradius", "lwrist", "lhand"))
    heights = {}
    for p, (s, n) in enumerate(zip(ds.seq_starts, ds.seq_lengths)):
        F = X[s : s + n, fist]
        k = int(np.argmax(F[:, 2]))  # strike frame
        assert F[k, 2] - F[0, 2] > 4.0  # reaches forward from the guard
        assert np.linalg.norm(F[k] - X[s + k, shoulder]) > 0.8 * arm  # arm (nearly) straight
        assert np.linalg.norm(F[-1] - F[0]) < 1.5  # back to guard
        heights.setdefault(ds.labels[p]["pattern"], []).append(F[k, 1])
    assert min(heights["high"]) > max(heights["middle"]) > 0
    assert min(heights["middle"]) > max(heights["low"])


def test_low_pattern_crouches(ds, X):
    sk = ds.skeleton
    for p, (s, n) in enumerate(zip(ds.seq_starts, ds.seq_lengths)):
        root_y = ds.Y[s : s + n, sk.channel_index("root.ty")]
        knee = ds.Y[s : s + n, sk.channel_index("ltibia.rx")]
        if ds.labels[p]["pattern"] == "low":
            assert root_y.min() < root_y[0] - 2.0 and knee.max() > knee[0] + 30
        else:
            assert np.ptp(root_y) < 1.0  # (a middle punch may blend slightly toward low)
        feet = X[s : s + n][:, [sk.joint_index("ltoes"), sk.joint_index("rtoes")], 1]
        assert feet.min() > -0.5 and feet.max() < 1.6  # feet stay near the ground


def test_mirror_is_reflection(ds, X):
    sk = ds.skeleton  # left/right symmetric, so mirroring = reflecting x and swapping sides
    Y = ds.Y[::50]
    Xm = fk_numpy(sk, mirror_poses(sk, Y))
    names = sk.joint_names
    swap = [
        names.index(
            ("r" + n[1:])
            if n[0] == "l" and n != "lowerback" and n != "lowerneck"
            else ("l" + n[1:])
            if n[0] == "r" and n != "root"
            else n
        )
        for n in names
    ]
    ref = X[::50][:, swap] * np.array([-1.0, 1.0, 1.0])
    np.testing.assert_allclose(Xm, ref, atol=1e-6)
