"""jaxlrl.checkpoint: round trip, NamedTuple templates, damaged steps, clear errors."""

from __future__ import annotations

import shutil
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np
import pytest

from jaxlrl import checkpoint
from jaxlrl.errors import JaxlrlError


class _State(NamedTuple):
    a: np.ndarray  # [5]
    b: np.ndarray  # [2, 3]


def _state(scale=1.0):
    return _State(jnp.arange(5.0) * scale, jnp.ones((2, 3), jnp.int32))


def test_round_trip_namedtuple_and_meta(tmp_path):
    checkpoint.save(tmp_path / "ck", 0, _state(), {"name": "x", "n": 3})
    checkpoint.save(tmp_path / "ck", 7, _state(2.0), {"name": "y", "n": 4})
    assert checkpoint.all_steps(tmp_path / "ck") == [0, 7]
    assert checkpoint.latest_step(tmp_path / "ck") == 7
    state, meta, step = checkpoint.restore(tmp_path / "ck", _state())
    assert isinstance(state, _State) and step == 7
    np.testing.assert_array_equal(state.a, np.arange(5.0) * 2.0)
    assert state.a.dtype == np.float64 and state.b.dtype == np.int32
    assert meta == {"name": "y", "n": 4}
    state0, meta0, _ = checkpoint.restore(tmp_path / "ck", _state(), step=0)
    np.testing.assert_array_equal(state0.a, np.arange(5.0))
    assert meta0["name"] == "x"


def test_missing_directory_is_clear(tmp_path):
    with pytest.raises(JaxlrlError, match="does not exist"):
        checkpoint.restore(tmp_path / "nope")
    (tmp_path / "empty").mkdir()
    with pytest.raises(JaxlrlError, match="no complete checkpoint"):
        checkpoint.restore(tmp_path / "empty")


def test_damaged_latest_step_falls_back(tmp_path):
    ck = tmp_path / "ck"
    checkpoint.save(ck, 1, _state(), {"n": 1})
    checkpoint.save(ck, 2, _state(3.0), {"n": 2})
    shutil.rmtree(ck / "2" / "state")
    with pytest.warns(checkpoint.CheckpointWarning, match="step 2"):
        state, meta, step = checkpoint.restore(ck, _state())
    assert step == 1 and meta == {"n": 1}
    with pytest.raises(JaxlrlError, match="state"):
        checkpoint.restore(ck, _state(), step=2)
    with pytest.raises(JaxlrlError, match="cannot be restored"):
        checkpoint.restore(ck, _state(), fallback=False)


def test_truncated_data_file_is_named(tmp_path):
    ck = tmp_path / "ck"
    checkpoint.save(ck, 0, _state(), {"n": 1})
    data = [p for p in (ck / "0" / "state").rglob("*") if p.is_file() and p.parent.name == "d"]
    assert data, "expected orbax data files"
    for p in data:
        p.write_bytes(p.read_bytes()[:3])
    with pytest.raises(JaxlrlError) as err:
        checkpoint.restore(ck, _state())
    assert str(ck) in str(err.value)
