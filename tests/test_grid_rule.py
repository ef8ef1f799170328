"""The grid chosen from the data (``pipeline.space.grid_shape_rule``): a known frame step
gives a known shape; the floor and cap hold; bad inputs are named errors."""

from __future__ import annotations

import numpy as np
import pytest

from jaxlrl.errors import JaxlrlError
from jaxlrl.pipeline.config import GRID_RULE_CAP, GRID_RULE_FLOOR
from jaxlrl.pipeline.space import grid_shape_rule


def _latents(step: float, span=(6.0, 3.0), n=61):
    """Two sequences: one along x, one along y, each with consecutive latents ``step`` apart
    (their bounding box ``span``)."""
    t = np.arange(n) * step
    tx, ty = t[t <= span[0] + 1e-9], t[t <= span[1] + 1e-9]
    a = np.stack([tx, np.zeros_like(tx)], -1)
    b = np.stack([np.zeros_like(ty), ty], -1)
    return np.concatenate([a, b]), np.array([0, len(a)])


def test_known_step_gives_known_shape():
    x, starts = _latents(0.1)  # box 6 × 3, margin 0.1: spans 7.2 × 3.6
    assert grid_shape_rule(x, starts, margin=0.1, cells_per_step=1.0) == (73, 37)
    assert grid_shape_rule(x, starts, margin=0.1, cells_per_step=0.5) == (37, 20)
    assert grid_shape_rule(x, starts, margin=0.0, cells_per_step=1.0) == (61, 31)
    # the same data at half the frame step: twice the cells (up to the +1)
    x2, starts2 = _latents(0.05, n=121)
    assert grid_shape_rule(x2, starts2, margin=0.0, cells_per_step=1.0) == (120, 61)  # cap
    x3, starts3 = _latents(0.05, span=(3.0, 1.5))
    assert grid_shape_rule(x3, starts3, margin=0.0, cells_per_step=1.0) == (61, 31)


def test_floor_and_cap():
    x, starts = _latents(1.0)  # 6 and 3 steps across: below the floor
    assert grid_shape_rule(x, starts, margin=0.0, cells_per_step=1.0) == (
        GRID_RULE_FLOOR,
        GRID_RULE_FLOOR,
    )
    x, starts = _latents(0.01, n=601)  # 600 and 300 steps: above the cap
    assert grid_shape_rule(x, starts, margin=0.0, cells_per_step=1.0) == (
        GRID_RULE_CAP,
        GRID_RULE_CAP,
    )
    assert grid_shape_rule(x, starts, margin=0.0, floor=5, cap=400) == (400, 400)


def test_the_step_is_measured_within_sequences():
    x, starts = _latents(0.1)
    # read as one sequence, the jump from the end of the x run to the start of the y run is
    # one more step; the median stays 0.1, so the shape does not change
    assert grid_shape_rule(x, np.array([0]), margin=0.0, cells_per_step=1.0) == (61, 31)


def test_bad_inputs_are_named():
    x, starts = _latents(0.1)
    with pytest.raises(JaxlrlError) as err:
        grid_shape_rule(x[:, :1], starts)
    assert err.value.field == "latents"
    with pytest.raises(JaxlrlError) as err:
        grid_shape_rule(np.zeros((5, 2)), np.array([0]))
    assert err.value.field == "latents"
    with pytest.raises(JaxlrlError) as err:
        grid_shape_rule(x, starts, cells_per_step=0.0)
    assert err.value.field == "cells_per_step"
    with pytest.raises(JaxlrlError) as err:
        grid_shape_rule(x, starts, floor=30, cap=20)
    assert err.value.field == "floor"
