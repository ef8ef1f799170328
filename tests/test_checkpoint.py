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
    (tmp_path / "tasks.toml").write_text("")
    with pytest.raises(JaxlrlError, match="is a file; expected a checkpoint folder"):
        checkpoint.restore(tmp_path / "tasks.toml")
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


def _flip(path, offset: int) -> None:
    data = bytearray(path.read_bytes())
    data[offset] ^= 0x5A
    path.write_bytes(bytes(data))


def test_every_file_of_a_step_has_a_checksum_and_any_flipped_byte_is_named(tmp_path):
    """One byte flipped anywhere (start, middle, end) in any file of the step — arrays,
    metadata, orbax's own files, the manifest itself — is detected, naming the step; the
    file restored, the step restores again."""
    ck = tmp_path / "ck"
    step_dir = checkpoint.save(ck, 0, _state(), {"n": 1})
    files = sorted(p for p in step_dir.rglob("*") if p.is_file())
    assert step_dir / checkpoint.MANIFEST_FILE in files and len(files) > 3
    for p in files:
        size = p.stat().st_size
        for offset in sorted({0, size // 2, size - 1}):
            _flip(p, offset)
            with pytest.raises(JaxlrlError, match="cannot be restored") as err:
                checkpoint.restore(ck, _state())
            assert "step 0" in str(err.value), p
            _flip(p, offset)
    state, _, _ = checkpoint.restore(ck, _state())
    np.testing.assert_array_equal(state.a, np.arange(5.0))


def test_extra_or_missing_file_or_link_is_damage(tmp_path):
    ck = tmp_path / "ck"
    step_dir = checkpoint.save(ck, 0, _state(), {"n": 1})
    (step_dir / "state" / "extra").write_bytes(b"x")
    with pytest.raises(JaxlrlError, match="not in the manifest"):
        checkpoint.restore(ck, _state())
    (step_dir / "state" / "extra").unlink()
    (step_dir / "state" / "extra").symlink_to(step_dir / checkpoint.MANIFEST_FILE)
    with pytest.raises(JaxlrlError, match="link or special file"):
        checkpoint.restore(ck, _state())
    (step_dir / "state" / "extra").unlink()
    (step_dir / checkpoint.MANIFEST_FILE).write_text("{}")
    with pytest.raises(JaxlrlError, match="manifest is missing or damaged"):
        checkpoint.restore(ck, _state())
    (step_dir / checkpoint.MANIFEST_FILE).unlink()  # a save killed before its manifest
    assert checkpoint.all_steps(ck) == []
    # (or a folder from a jaxlrl before manifests): the step is named, and why
    with pytest.raises(JaxlrlError, match="no complete checkpoint step.*step.s. 0 hold no"):
        checkpoint.restore(ck, _state())


def test_damaged_newest_step_falls_back_to_the_intact_one(tmp_path):
    ck = tmp_path / "ck"
    checkpoint.save(ck, 1, _state(), {"n": 1})
    step2 = checkpoint.save(ck, 2, _state(3.0), {"n": 2})
    data = next(p for p in (step2 / "state").rglob("*") if p.is_file() and p.parent.name == "d")
    _flip(data, data.stat().st_size // 2)
    with pytest.warns(checkpoint.CheckpointWarning, match="does not match its manifest"):
        _, meta, step = checkpoint.restore(ck, _state())
    assert step == 1 and meta == {"n": 1}


def test_a_symlinked_checkpoint_folder_is_not_written_through(tmp_path):
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    (tmp_path / "ck").symlink_to(elsewhere)
    with pytest.raises(JaxlrlError, match="symbolic link"):
        checkpoint.save(tmp_path / "ck", 0, _state())
    assert list(elsewhere.iterdir()) == []
