"""Property-based robustness of every text input (issue: reliability).

Random mutations of valid ASF, AMC, BVH and task files — truncation, deleted lines, swapped
tokens, huge numbers, NaN, garbage tokens, non-UTF-8 bytes — must either parse or raise
:class:`JaxlrlError`; never another exception, never a hang (hypothesis deadline).
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from jaxlrl import motion
from jaxlrl.errors import JaxlrlError
from jaxlrl.pipeline import load_task_file

SETTINGS = settings(
    max_examples=150,
    deadline=2000,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)

TASKS_TOML = b"""seeds = 4
start = "guard"
[learner]
episodes = 50
[[task]]
name = "a"
target = { min = [-2, 12, 18], max = [2, 15, 23] }
obstacles = [ { min = [-2, 12, 18], max = [0, 15, 23] } ]
"""


@pytest.fixture(scope="module")
def valid_files(cmu_path):
    asf = (cmu_path / "13.asf").read_bytes()
    with open(cmu_path / "13_17.amc", "rb") as fh:
        lines = [next(fh) for _ in range(3 + 3 * 30)]  # header + 3 frames
    amc = b"".join(lines)
    sk = motion.load_asf(cmu_path / "13.asf")
    poses = motion.parse_amc(amc.decode(), sk)
    with tempfile.TemporaryDirectory() as d:
        motion.save_bvh(Path(d) / "x.bvh", sk, poses, fps=120.0)
        bvh = (Path(d) / "x.bvh").read_bytes()
    return {"asf": asf, "amc": amc, "bvh": bvh, "toml": TASKS_TOML, "skeleton": sk}


_REPLACEMENTS = [
    b"1e308",
    b"-1e308",
    b"nan",
    b"inf",
    b"x",
    b"",
    b"(",
    b")",
    b"\xff\xfe",
    b"\x00",
    b"999999999999999999999",
    b"begin",
    b"end",
    b"{",
    b"]",
]


@st.composite
def mutations(draw, data: bytes):
    lines = data.split(b"\n")
    kind = draw(st.sampled_from(["truncate", "delete", "swap", "replace", "insert", "dup"]))
    if kind == "truncate":
        return data[: draw(st.integers(0, max(0, len(data) - 1)))]
    i = draw(st.integers(0, len(lines) - 1))
    if kind == "delete":
        return b"\n".join(lines[:i] + lines[i + 1 :])
    if kind == "dup":
        return b"\n".join(lines[:i] + [lines[i]] + lines[i:])
    toks = lines[i].split(b" ")
    j = draw(st.integers(0, len(toks) - 1))
    if kind == "swap":
        k = draw(st.integers(0, len(toks) - 1))
        toks[j], toks[k] = toks[k], toks[j]
        if j == k:  # swap with a token of another line
            other = lines[draw(st.integers(0, len(lines) - 1))].split(b" ")
            toks[j] = other[draw(st.integers(0, len(other) - 1))]
    elif kind == "replace":
        toks[j] = draw(st.sampled_from(_REPLACEMENTS))
    else:
        toks.insert(j, draw(st.sampled_from(_REPLACEMENTS)))
    lines[i] = b" ".join(toks)
    return b"\n".join(lines)


def _only_project_errors(load, blob: bytes, suffix: str):
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / f"input{suffix}"
        path.write_bytes(blob)
        try:
            out = load(path)
        except JaxlrlError as err:
            assert str(path) in str(err)  # the message names the file
            return None
        return out


def _check_poses(poses):
    assert np.all(np.isfinite(np.asarray(poses)))


@given(data=st.data())
@SETTINGS
def test_asf_mutations(valid_files, data):
    blob = data.draw(mutations(valid_files["asf"]))
    sk = _only_project_errors(motion.load_asf, blob, ".asf")
    if sk is not None:
        assert sk.n_channels == len(sk.channel_names)


@given(data=st.data())
@SETTINGS
def test_amc_mutations(valid_files, data):
    blob = data.draw(mutations(valid_files["amc"]))
    poses = _only_project_errors(
        lambda p: motion.load_amc(p, valid_files["skeleton"]), blob, ".amc"
    )
    if poses is not None:
        _check_poses(poses)
        assert poses.shape[1] == valid_files["skeleton"].n_channels


@given(data=st.data())
@SETTINGS
def test_bvh_mutations(valid_files, data):
    blob = data.draw(mutations(valid_files["bvh"]))
    out = _only_project_errors(motion.load_bvh, blob, ".bvh")
    if out is not None:
        _check_poses(out[1])


@given(data=st.data())
@SETTINGS
def test_task_file_mutations(valid_files, data):
    blob = data.draw(mutations(valid_files["toml"]))
    tf = _only_project_errors(load_task_file, blob, ".toml")
    if tf is not None:
        for t in tf.tasks:
            assert all(a <= b for a, b in zip(t.target.lo, t.target.hi))
