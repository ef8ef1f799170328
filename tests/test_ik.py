"""Inverse kinematics, and the embedded keyframes' fists where the generator says they are."""

import numpy as np
import pytest

from jaxlrl import motion
from jaxlrl.motion import synth

FREE = ("lclavicle.ry", "lclavicle.rz", "lhumerus.rx", "lhumerus.ry", "lhumerus.rz", "lradius.rx")


def _fist_from_root(sk, pose):
    joints = motion.fk_numpy(sk, pose[None])[0]
    return (joints[motion.effector_index(sk, "left_fist")] - joints[0]) / sk.length_unit


def test_solve_ik_reaches_a_reachable_target_within_limits():
    sk = synth.default_skeleton()
    start = synth.keyframe(sk, "guard")
    target = _fist_from_root(sk, synth.keyframe(sk, "middle")) + np.array([1.0, 1.0, -2.0])
    pose, loss = motion.solve_ik(
        sk,
        start,
        FREE,
        motion.effector_index(sk, "left_fist"),
        target,
        scale=1 / sk.length_unit,
        reg=0.0,
        steps=2000,
    )
    np.testing.assert_allclose(_fist_from_root(sk, pose), target, atol=0.05)
    lim = sk.channel_limits
    assert np.all(pose >= lim[:, 0]) and np.all(pose <= lim[:, 1])
    untouched = [i for i, c in enumerate(sk.channel_names) if c not in FREE]
    np.testing.assert_array_equal(pose[untouched], start[untouched])
    assert loss < 0.01


def test_elbow_cap_lowers_the_elbow():
    sk = synth.default_skeleton()
    elbow = sk.joint_index("lhumerus")
    start = synth.keyframe(sk, "middle")
    free_pose, _ = motion.solve_ik(
        sk,
        start,
        FREE,
        motion.effector_index(sk, "left_fist"),
        (3.5, 9.5, 16.0),
        scale=1 / sk.length_unit,
        reg=0.0,
    )
    capped, _ = motion.solve_ik(
        sk,
        start,
        FREE,
        motion.effector_index(sk, "left_fist"),
        (3.5, 9.5, 16.0),
        scale=1 / sk.length_unit,
        reg=0.0,
        below=(elbow, 3.0),
    )

    def elbow_y(p):
        j = motion.fk_numpy(sk, p[None])[0]
        return (j[elbow, 1] - j[0, 1]) / sk.length_unit

    # a soft penalty: it trades elbow height against the fist error, lowering the elbow
    assert elbow_y(capped) < elbow_y(free_pose) - 1.0


@pytest.mark.parametrize(
    ("name", "target"),
    [
        ("guard", (3.0, 19.0, 10.0)),
        ("high", (-1.5, 21.5, 22.5)),
        ("middle", (-1.5, 13.0, 24.0)),
        ("low", (-1.0, 7.5, 21.5)),
        ("crouch_guard", (3.0, 19.0, 10.0)),
    ],
)
def test_keyframe_fists_where_the_docstring_says(name, target):
    sk = synth.default_skeleton()
    np.testing.assert_allclose(_fist_from_root(sk, synth.keyframe(sk, name)), target, atol=0.3)
