"""Coordinate readings of task boxes: origins, units and their errors."""

import numpy as np
import pytest

from jaxlrl.errors import JaxlrlError
from jaxlrl.pipeline import coords


def test_inches_from_the_root_by_hand():
    # CMU: data = inches × 0.45; a fist 9 data units above and 4.5 in front of the pelvis
    fist = np.array([[1.0, 26.0, 4.5]])
    root = np.array([[1.0, 17.0, 0.0]])
    got = coords.to_reading(fist, root, coords.PAPER_READING, 0.45)
    np.testing.assert_allclose(got, [[0.0, 20.0, 10.0]])


def test_units_chain_and_ground_frame():
    p = np.array([[0.45, 0.9, -0.45]])
    ground_m = coords.to_reading(p, None, coords.Reading("ground", "m"), 0.45)
    np.testing.assert_allclose(ground_m, [[0.0254, 0.0508, -0.0254]])
    ground_cm = coords.to_reading(p, None, coords.Reading("ground", "cm"), 0.45)
    np.testing.assert_allclose(ground_cm, 100 * ground_m)
    assert coords.unit_scale("data", 0.45) == 1.0


def test_arm_chains_are_shifted_per_state():
    arm = np.arange(2 * 3 * 3, dtype=float).reshape(2, 3, 3)
    root = np.array([[1.0, 1.0, 1.0], [2.0, 2.0, 2.0]])
    got = coords.to_reading(arm, root, coords.Reading("root", "data"), 0.45)
    np.testing.assert_allclose(got, arm - root[:, None])


@pytest.mark.parametrize(
    ("frame", "units", "field"), [("pelvis", "inch", "frame"), ("root", "feet", "units")]
)
def test_bad_reading_names_the_field(frame, units, field):
    with pytest.raises(JaxlrlError) as err:
        coords.Reading(frame, units)
    assert err.value.field == field


def test_root_shape_is_checked():
    with pytest.raises(JaxlrlError, match="root positions"):
        coords.to_reading(np.zeros((3, 3)), np.zeros((2, 3)), coords.PAPER_READING, 0.45)


def test_box_counts_by_hand():
    # three states: root at the origin; fists at 10, 20 and 30 data units forward
    joints = np.zeros((3, 2, 3))
    joints[:, 1, 2] = [10.0, 20.0, 30.0]
    variance = np.array([0.1, 0.5, 0.1])
    boxes = {"near": ([-1, -1, 19], [1, 1, 21]), "far": ([-1, -1, 60], [1, 1, 70])}
    data_joints = joints[:1].repeat(4, axis=0)  # four frames, all with the fist at z = 10
    got = coords.box_counts(
        joints,
        variance,
        0.2,
        boxes,
        coords.Reading("ground", "data"),
        effector=1,
        length_unit=0.45,
        data_joints=data_joints,
    )
    assert got["near"] == {"states": 1, "confident_states": 0, "data_frames": 0}
    assert got["far"] == {"states": 0, "confident_states": 0, "data_frames": 0}
    # read in inches (z / 0.45): 10 units = 22.2 in, 30 units = 66.7 in
    inch = coords.box_counts(
        joints,
        variance,
        0.2,
        {"b": ([-1, -1, 60], [1, 1, 70])},
        coords.Reading("ground", "inch"),
        effector=1,
        length_unit=0.45,
    )
    assert inch["b"] == {"states": 1, "confident_states": 1}
