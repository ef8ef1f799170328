"""AMC reader/writer: real takes, exact round trip, every malformed-input case."""

import numpy as np
import pytest

from jaxlrl.errors import JaxlrlError
from jaxlrl.motion import load_amc, load_asf, parse_amc, save_amc


@pytest.fixture(scope="module")
def sk(cmu_path):
    return load_asf(cmu_path / "13.asf")


@pytest.fixture(scope="module")
def head_text(cmu_path):
    """The first 5 frames of 13_17 (header + 5 × 30 lines)."""
    lines = (cmu_path / "13_17.amc").read_text().splitlines()
    return "\n".join(lines[: 3 + 5 * 30]) + "\n"


def test_load_13_17(cmu_path, sk):
    Y = load_amc(cmu_path / "13_17.amc", sk)
    assert Y.shape == (4840, 62) and Y.dtype == np.float64
    names = sk.channel_names
    assert Y[0, names.index("root.tx")] == 4.10189 and Y[0, names.index("root.rz")] == 7.2842
    assert Y[0, names.index("lradius.rx")] == 124.969
    assert Y[0, names.index("lhand.rz")] == 20.1124
    assert np.abs(Y[:, names.index("root.rx")]).max() > 1000  # the ±1070° root angles


def test_roundtrip(tmp_path, cmu_path, sk, head_text):
    Y = parse_amc(head_text, sk)
    rng = np.random.default_rng(0)
    Y2 = Y + rng.normal(size=Y.shape) * 1e-3  # full-precision values
    save_amc(tmp_path / "x.amc", sk, Y2)
    np.testing.assert_array_equal(load_amc(tmp_path / "x.amc", sk), Y2)


def _bad(text, frame_line, new):
    lines = text.splitlines()
    k = next(i for i, l in enumerate(lines) if l.startswith(frame_line))
    if new is None:
        del lines[k]
    else:
        lines[k] = new
    return "\n".join(lines) + "\n", k + 1


@pytest.mark.parametrize(
    "prefix,new,what",
    [
        ("lradius 124.969", "lradius 124.969 3.0", "expected 1 values, got 2"),
        ("lhumerus -23.1958", "lhumerus -23.1958 3.9557", "expected 3 values, got 2"),
        ("ltibia 48.2007", "ltibia 4x8", "expected a number"),
        ("ltibia 48.2007", "ltibia nan", "finite"),
        ("ltibia 48.2007", "ltibia -inf", "finite"),
        ("ltibia 48.2007", "ltibiaz 48.2007", "not in the skeleton"),
        ("ltibia 48.2007", "lhipjoint 1.0", "has no dofs"),
    ],
)
def test_bad_rows(sk, head_text, prefix, new, what):
    bad, line = _bad(head_text, prefix, new)
    with pytest.raises(JaxlrlError, match=what) as err:
        parse_amc(bad, sk, file="bad.amc")
    assert err.value.file == "bad.amc" and err.value.line == line


def test_missing_bone(sk, head_text):
    bad, line = _bad(head_text, "lfemur -20.827", None)  # frame 1 lacks lfemur
    with pytest.raises(JaxlrlError, match="missing bone") as err:
        parse_amc(bad, sk, file="bad.amc")
    # reported at the next frame number, where frame 1 closes
    assert bad.splitlines()[err.value.line - 1].strip() == "2"


def test_truncated(sk, head_text):
    cut = "\n".join(head_text.splitlines()[:-10])
    with pytest.raises(JaxlrlError, match="missing bone") as err:
        parse_amc(cut, sk, file="cut.amc")
    assert err.value.line == len(cut.splitlines())
    with pytest.raises(JaxlrlError, match="no frames"):
        parse_amc(":FULLY-SPECIFIED\n:DEGREES\n", sk, file="empty.amc")
