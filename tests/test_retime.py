"""Retiming a path to the capture's speed: arc length in pose space, even resampling, holds."""

from __future__ import annotations

import numpy as np
import pytest

from jaxlrl.errors import JaxlrlError
from jaxlrl.motion.retime import arc_length, arc_length_params, hold_ends


def _line(n: int, length: float, joints: int = 3) -> np.ndarray:
    """``[n, J, 3]``: every joint moves along +x at constant speed over ``length``."""
    t = np.linspace(0.0, length, n)
    X = np.zeros((n, joints, 3))
    X[:, :, 0] = t[:, None]
    X[:, :, 1] = np.arange(joints)[None]
    return X


def test_arc_length_is_the_rms_joint_path_length():
    X = _line(11, 5.0)
    np.testing.assert_allclose(arc_length(X), np.linspace(0, 5.0, 11))
    # one joint moves 2, the other stays: RMS over joints = sqrt((4 + 0) / 2)
    Y = np.zeros((2, 2, 3))
    Y[1, 0, 2] = 2.0
    np.testing.assert_allclose(arc_length(Y), [0.0, np.sqrt(2.0)])


def test_params_are_even_in_arc_length_and_no_farther_than_the_step():
    X = _line(101, 5.0)  # 5 units over 100 samples
    p = arc_length_params(X, 0.3)  # ceil(5 / 0.3) = 17 arcs of 5/17 each
    assert len(p) == 18 and p[0] == 0.0 and p[-1] == pytest.approx(100.0)
    np.testing.assert_allclose(np.diff(p), 100.0 / 17)
    # uneven sampling of the same line: the parameters follow arc length, not sample count
    t = np.linspace(0, 1, 201) ** 2 * 5.0
    Xu = np.zeros((201, 1, 3))
    Xu[:, 0, 0] = t
    pu = arc_length_params(Xu, 0.5)
    pos = np.interp(pu, np.arange(201), t)
    np.testing.assert_allclose(np.diff(pos), 0.5, atol=1e-9)


def test_a_still_path_gives_one_frame_and_bad_steps_are_named():
    assert arc_length_params(np.zeros((5, 2, 3)), 0.1).tolist() == [0.0]
    with pytest.raises(JaxlrlError, match="frame step"):
        arc_length_params(_line(3, 1.0), 0.0)
    with pytest.raises(JaxlrlError, match=r"\[M, J, 3\]"):
        arc_length(np.zeros((3, 2)))


def test_hold_ends_repeats_first_and_last():
    f = np.arange(3)[:, None] * np.ones((1, 2))
    h = hold_ends(f, 2)
    assert h[:, 0].tolist() == [0, 0, 0, 1, 2, 2, 2]
    assert np.array_equal(hold_ends(f, 0), f)
    with pytest.raises(JaxlrlError):
        hold_ends(f, -1)
