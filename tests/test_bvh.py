"""BVH export: our reader and the independent ``bvhio`` parser reproduce the FK joint positions."""

import numpy as np
import pytest

from jaxlrl.errors import JaxlrlError
from jaxlrl.motion import fk_numpy, load_amc, load_asf, load_bvh, parse_bvh, save_bvh
from jaxlrl.motion.bvh import BvhFrameCountWarning


@pytest.fixture(scope="module")
def exported(cmu_path, tmp_path_factory):
    sk = load_asf(cmu_path / "13.asf")
    Y = load_amc(cmu_path / "13_17.amc", sk)[::400]  # 13 frames spread over the take
    path = tmp_path_factory.mktemp("bvh") / "take.bvh"
    save_bvh(path, sk, Y, fps=120.0)
    return sk, Y, path


def _bone_starts(sk, X):
    par = np.array(sk.parents)
    return np.concatenate([X[:, :1], X[:, par[1:]]], axis=1)


def test_reader_roundtrip(exported):
    sk, Y, path = exported
    bsk, P, fps = load_bvh(path)
    assert fps == pytest.approx(120.0) and P.shape == (len(Y), 6 + 3 * len(sk.bones))
    assert bsk.names == sk.joint_names
    X = fk_numpy(sk, Y)
    pos = bsk.positions(P)
    np.testing.assert_allclose(pos[:, : sk.n_joints], _bone_starts(sk, X), atol=1e-9)
    leaves = [p for p, _ in bsk.end_sites]
    np.testing.assert_allclose(pos[:, sk.n_joints :], X[:, leaves], atol=1e-9)


def test_bvhio_independent_parser(exported):
    bvhio = pytest.importorskip("bvhio")
    sk, Y, path = exported
    root = bvhio.readAsHierarchy(str(path))
    X = _bone_starts(sk, fk_numpy(sk, Y))
    for f in range(len(Y)):
        root.loadPose(f)
        for j, name in enumerate(sk.joint_names):
            joint = root if j == 0 else root.filter(name)[0]
            np.testing.assert_allclose(np.array(list(joint.PositionWorld)), X[f, j], atol=2e-3)


_GOOD = """HIERARCHY
ROOT root
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation
  JOINT a
  {
    OFFSET 0 1 0
    CHANNELS 3 Zrotation Yrotation Xrotation
    End Site
    {
      OFFSET 0 1 0
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.0333333
0 0 0 0 0 0 0 0 0
1 2 3 10 20 30 5 5 5
"""


def test_good_small():
    sk, P, fps = parse_bvh(_GOOD)
    assert sk.names == ("root", "a") and P.shape == (2, 9) and fps == pytest.approx(30.0, rel=1e-5)
    np.testing.assert_allclose(sk.positions(P[:1])[0], [[0, 0, 0], [0, 1, 0], [0, 2, 0]])


@pytest.mark.parametrize(
    "old,new,line,what",
    [
        ("1 2 3 10 20 30 5 5 5", "1 2 3 10 20 30 5 5", 20, "expected 9 values"),
        ("1 2 3 10 20 30 5 5 5", "1 2 x 10 20 30 5 5 5", 20, "expected a number"),
        ("1 2 3 10 20 30 5 5 5", "1 2 nan 10 20 30 5 5 5", 20, "finite"),
        ("1 2 3 10 20 30 5 5 5", "1 2 inf 10 20 30 5 5 5", 20, "finite"),
        (
            "    CHANNELS 3 Zrotation Yrotation Xrotation",
            "    CHANNELS 3 Zrotation Wrotation Xrotation",
            9,
            "unknown channel",
        ),
        ("  JOINT a\n", "  JOINT\n", 6, "expected 'JOINT <name>'"),
        ("    OFFSET 0 1 0\n    CHANNELS", "    OFFSET 0 1\n    CHANNELS", 8, "expected 3 numbers"),
    ],
)
def test_bad_bvh(old, new, line, what):
    bad = _GOOD.replace(old, new, 1)
    assert bad != _GOOD
    with pytest.raises(JaxlrlError, match=what) as err:
        parse_bvh(bad, file="bad.bvh")
    assert err.value.file == "bad.bvh" and err.value.line == line


def test_fewer_frame_rows_than_header_read_with_warning():
    lines = _GOOD.splitlines()
    with pytest.warns(BvhFrameCountWarning, match=r"cut\.bvh.*'Frames: 2' but 1 frame rows"):
        sk, P, _ = parse_bvh("\n".join(lines[:-1]) + "\n", file="cut.bvh")
    np.testing.assert_array_equal(P, np.zeros((1, 9)))


def test_more_frame_rows_than_header_read_with_warning():
    extra = _GOOD + "2 2 2 0 0 0 1 1 1\n"
    with pytest.warns(BvhFrameCountWarning, match=r"long\.bvh.*'Frames: 2' but 3 frame rows"):
        _, P, _ = parse_bvh(extra, file="long.bvh")
    assert P.shape == (3, 9)
    np.testing.assert_array_equal(P[2], [2, 2, 2, 0, 0, 0, 1, 1, 1])


def test_matching_frame_rows_do_not_warn():
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        parse_bvh(_GOOD)


def test_truncated_bvh():
    lines = _GOOD.splitlines()
    with pytest.raises(JaxlrlError, match="no frame rows") as err:
        parse_bvh("\n".join(lines[:-2]) + "\n", file="cut.bvh")
    assert err.value.field == "Frames"
    with pytest.raises(JaxlrlError, match="truncated") as err:
        parse_bvh("\n".join(lines[:9]) + "\n", file="cut.bvh")
    assert err.value.line == 9
