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
