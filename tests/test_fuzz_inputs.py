"""Property-based robustness of every text input (issue: reliability).

Random mutations of valid ASF, AMC, BVH and task files (TOML and JSON) — truncation,
deleted lines, swapped tokens, huge numbers, NaN, garbage tokens, non-UTF-8 bytes, a
byte-order mark, deep nesting — must either parse or raise :class:`JaxlrlError`; never
another exception, never a hang (hypothesis deadline). CI runs :data:`EXAMPLES` per format
(600 in all); ``experiments/fuzz.py`` runs the same targets with 10^4 per format.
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

#: Examples per format in CI (5 formats: 600 in all).
EXAMPLES = 120

SETTINGS = settings(
    max_examples=EXAMPLES,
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

TASKS_JSON = b"""{
  "seeds": 4,
  "start": "guard",
  "learner": {"episodes": 50},
  "task": [
    {"name": "a",
     "target": {"min": [-2, 12, 18], "max": [2, 15, 23]},
     "obstacles": [{"min": [-2, 12, 18], "max": [0, 15, 23]}]}
  ]
}
"""


@pytest.fixture(scope="module")
def valid_files(cmu_path):
    return make_valid_files(cmu_path)


def make_valid_files(cmu_path: Path) -> dict:
    """The valid files every mutation starts from (CMU 13 skeleton, 3 AMC frames, their
    BVH export, the task files) and the skeleton the AMC is read with."""
    asf = (cmu_path / "13.asf").read_bytes()
    with open(cmu_path / "13_17.amc", "rb") as fh:
        lines = [next(fh) for _ in range(3 + 3 * 30)]  # header + 3 frames
    amc = b"".join(lines)
    sk = motion.load_asf(cmu_path / "13.asf")
    poses = motion.parse_amc(amc.decode(), sk)
    with tempfile.TemporaryDirectory() as d:
        motion.save_bvh(Path(d) / "x.bvh", sk, poses, fps=120.0)
        bvh = (Path(d) / "x.bvh").read_bytes()
    return {
        "asf": asf,
        "amc": amc,
        "bvh": bvh,
        "toml": TASKS_TOML,
        "json": TASKS_JSON,
        "skeleton": sk,
    }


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
    b"\xef\xbb\xbf",  # a UTF-8 byte-order mark
    b"[" * 5000,  # nesting past every parser's limit
    b"{a = " * 3000,
    b'{"a": ' * 3000,
    b"a." * 3000 + b"a",
    b"1e39",  # finite float64, inf in float32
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


@st.composite
def mutation_chains(draw, data: bytes, max_steps: int = 3):
    """One to ``max_steps`` :func:`mutations` applied in turn (a larger space of inputs
    than single mutations of the short task files)."""
    for _ in range(draw(st.integers(1, max_steps))):
        data = draw(mutations(data))
    return data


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


def check_task_file(blob: bytes, suffix: str):
    tf = _only_project_errors(load_task_file, blob, suffix)
    if tf is not None:
        for t in tf.tasks:
            assert all(a <= b for a, b in zip(t.target.lo, t.target.hi))


#: format -> (the valid file's key in ``valid_files``, check(valid_files, mutated blob)):
#: the fuzz targets, shared with ``experiments/fuzz.py``.
TARGETS = {
    "asf": lambda v, blob: _check_asf(blob),
    "amc": lambda v, blob: _check_amc(v, blob),
    "bvh": lambda v, blob: _check_bvh(blob),
    "toml": lambda v, blob: check_task_file(blob, ".toml"),
    "json": lambda v, blob: check_task_file(blob, ".json"),
}


def _check_asf(blob):
    sk = _only_project_errors(motion.load_asf, blob, ".asf")
    if sk is not None:
        assert sk.n_channels == len(sk.channel_names)


def _check_amc(valid_files, blob):
    poses = _only_project_errors(
        lambda p: motion.load_amc(p, valid_files["skeleton"]), blob, ".amc"
    )
    if poses is not None:
        _check_poses(poses)
        assert poses.shape[1] == valid_files["skeleton"].n_channels


def _check_bvh(blob):
    out = _only_project_errors(motion.load_bvh, blob, ".bvh")
    if out is not None:
        _check_poses(out[1])
        # the same file as fitting input: a rig, or a JaxlrlError naming the file
        take = _only_project_errors(lambda p: motion.load_bvh_rig(p, units="inch"), blob, ".bvh")
        if take is not None:
            assert take.poses.shape[1] == take.skeleton.n_channels
            motion.effector_index(take.skeleton, "left_fist")


@given(data=st.data())
@SETTINGS
def test_task_file_mutations(valid_files, data):
    check_task_file(data.draw(mutation_chains(valid_files["toml"])), ".toml")


@given(data=st.data())
@SETTINGS
def test_json_task_file_mutations(valid_files, data):
    check_task_file(data.draw(mutation_chains(valid_files["json"])), ".json")


@given(data=st.data())
@SETTINGS
def test_asf_mutations(valid_files, data):
    _check_asf(data.draw(mutation_chains(valid_files["asf"])))


@given(data=st.data())
@SETTINGS
def test_amc_mutations(valid_files, data):
    _check_amc(valid_files, data.draw(mutation_chains(valid_files["amc"])))


@given(data=st.data())
@SETTINGS
def test_bvh_mutations(valid_files, data):
    _check_bvh(data.draw(mutation_chains(valid_files["bvh"])))
