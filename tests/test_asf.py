"""ASF parser: real CMU skeleton and every malformed-input case."""

import json

import pytest

from jaxlrl.errors import JaxlrlError
from jaxlrl.motion import load_asf, parse_asf, skeleton_from_dict, skeleton_to_dict


@pytest.fixture(scope="module")
def asf_text(cmu_path):
    return (cmu_path / "13.asf").read_text()


def test_cmu_skeleton(cmu_path):
    sk = load_asf(cmu_path / "13.asf")
    assert sk.length_unit == 0.45 and sk.angle_unit == "deg"
    assert sk.root_order == ("tx", "ty", "tz", "rx", "ry", "rz") and sk.root_axis == "XYZ"
    assert len(sk.bones) == 30 and sk.n_joints == 31 and sk.n_channels == 62
    fem = sk.bone("lfemur")
    assert fem.id == 2 and fem.parent == "lhipjoint" and fem.length == pytest.approx(7.61162)
    assert (
        fem.axis == (0.0, 0.0, 20.0) and fem.axis_order == "XYZ" and fem.dofs == ("rx", "ry", "rz")
    )
    assert fem.limits == ((-160.0, 20.0), (-70.0, 70.0), (-60.0, 70.0))
    assert sk.bone("lhipjoint").dofs == () and sk.bone("lthumb").parent == "lwrist"
    assert sk.bone("lclavicle").parent == "thorax"
    names = sk.channel_names
    assert names[:7] == (
        "root.tx",
        "root.ty",
        "root.tz",
        "root.rx",
        "root.ry",
        "root.rz",
        "lfemur.rx",
    )
    assert sk.channel_index("lhumerus.rz") == names.index("lhumerus.rz")
    assert sk.parents[sk.joint_index("lhand")] == sk.joint_index("lwrist")
    assert sk.to_metres(0.45) == pytest.approx(0.0254)
    assert sk.from_metres(sk.to_metres(17.5)) == pytest.approx(17.5)


def test_skeleton_dict_roundtrip(cmu_path):
    sk = load_asf(cmu_path / "13.asf")
    d = json.loads(json.dumps(skeleton_to_dict(sk)))
    assert skeleton_from_dict(d) == sk
    assert hash(skeleton_from_dict(d)) == hash(sk)


def _replace(text, old, new, count=1):
    assert old in text
    return text.replace(old, new, count)


def _line_of(text, needle):
    return next(i + 1 for i, l in enumerate(text.splitlines()) if needle in l)


@pytest.mark.parametrize(
    "old,new,needle,what",
    [
        (
            "direction 0.34202 -0.939693 0  ",
            "direction 0.34202 abc 0",
            "direction 0.34202 abc",
            "number",
        ),
        ("length 7.61162", "length nan", "length nan", "finite"),
        ("length 7.61162", "length inf", "length inf", "finite"),
        (
            "direction 0.34202 -0.939693 0  ",
            "direction 0.34202 -0.939693",
            "direction 0.34202 -0.939693\n",
            "3 numbers",
        ),
        (
            "    dof rx ry rz\n    limits (-160.0 20.0)",
            "    dof rx qq rz\n    limits (-160.0 20.0)",
            "dof rx qq rz",
            "dofs",
        ),
        ("lfemur ltibia", "lfemur ltibiaX", "lfemur ltibiaX", "unknown bone"),
    ],
)
def test_bad_asf(asf_text, old, new, needle, what):
    bad = _replace(asf_text, old, new)
    line = _line_of(bad, needle.strip())
    with pytest.raises(JaxlrlError, match=what) as err:
        parse_asf(bad, file="bad.asf")
    assert err.value.file == "bad.asf" and err.value.line == line
    assert "bad.asf:" in str(err.value)


def test_bone_missing_from_hierarchy(asf_text):
    bad = _replace(asf_text, "    lfoot ltoes\n", "")
    with pytest.raises(JaxlrlError, match="missing from the hierarchy") as err:
        parse_asf(bad, file="bad.asf")
    assert err.value.line == _line_of(bad, "name ltoes")


def test_truncated_asf(asf_text):
    k = asf_text.index("name lhumerus")
    cut = asf_text[: asf_text.index("\n", asf_text.index("length", k)) + 1]  # ends inside the bone
    with pytest.raises(JaxlrlError, match="truncated") as err:
        parse_asf(cut, file="cut.asf")
    assert err.value.file == "cut.asf" and err.value.line == len(cut.splitlines())
    cut2 = asf_text[: asf_text.index("rhand rfingers")]
    with pytest.raises(JaxlrlError, match="truncated"):
        parse_asf(cut2, file="cut.asf")


def test_missing_file(tmp_path):
    with pytest.raises(JaxlrlError, match="cannot read") as err:
        load_asf(tmp_path / "nope.asf")
    assert "nope.asf" in str(err.value)
