"""Forward kinematics against an independent NumPy implementation and ASF invariants."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxlrl.errors import JaxlrlError
from jaxlrl.motion import (
    arm_indices,
    effector_index,
    fk,
    fk_numpy,
    load_amc,
    load_asf,
    rest_positions,
)


@pytest.fixture(scope="module")
def sk(cmu_path):
    return load_asf(cmu_path / "13.asf")


@pytest.fixture(scope="module")
def take(cmu_path, sk):
    return load_amc(cmu_path / "13_17.amc", sk)


@pytest.fixture(scope="module")
def positions(sk, take):
    return fk_numpy(sk, take)


def _R(axis, a):
    c, s = np.cos(a), np.sin(a)
    return {
        "x": np.array([[1, 0, 0], [0, c, -s], [0, s, c]]),
        "y": np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]),
        "z": np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]),
    }[axis]


def numpy_fk(sk, pose):
    """Independent per-bone recursion (dict by bone name), ASF: G = G_p C M C^-1."""
    vals = dict(zip(sk.channel_names, pose))
    pos = {"root": np.array([vals["root.tx"], vals["root.ty"], vals["root.tz"]])}
    rot = {
        "root": _R("z", np.deg2rad(vals["root.rz"]))
        @ _R("y", np.deg2rad(vals["root.ry"]))
        @ _R("x", np.deg2rad(vals["root.rx"]))
    }
    todo = list(sk.bones)
    while todo:
        b = todo.pop(0)
        if b.parent not in pos:
            todo.append(b)
            continue
        ax = np.deg2rad(b.axis)
        C = _R("z", ax[2]) @ _R("y", ax[1]) @ _R("x", ax[0])
        M = np.eye(3)
        for d in b.dofs:  # applied in dof order
            M = _R(d[1], np.deg2rad(vals[f"{b.name}.{d}"])) @ M
        rot[b.name] = rot[b.parent] @ C @ M @ C.T
        pos[b.name] = pos[b.parent] + rot[b.name] @ (np.asarray(b.direction) * b.length)
    return np.stack([pos[n] for n in sk.joint_names])


def test_matches_numpy_reference(sk, take, positions):
    for f in (0, 1234, 4839):
        np.testing.assert_allclose(positions[f], numpy_fk(sk, take[f]), atol=1e-10)


def test_bone_lengths_preserved(sk, positions):
    par = np.array(sk.parents)
    lengths = np.array([0.0] + [b.length * np.linalg.norm(b.direction) for b in sk.bones])
    seg = np.linalg.norm(positions[:, 1:] - positions[:, par[1:]], axis=-1)
    np.testing.assert_allclose(seg, np.broadcast_to(lengths[1:], seg.shape), atol=1e-9)


def test_zero_pose_is_rest(sk):
    X = fk_numpy(sk, np.zeros((1, sk.n_channels)))[0]  # reuses the module's compiled chunk
    np.testing.assert_allclose(X, rest_positions(sk), atol=1e-12)
    lhand = sk.joint_index("lhand")
    expect = sum(
        np.asarray(sk.bone(n).direction) * sk.bone(n).length
        for n in (
            "lowerback",
            "upperback",
            "thorax",
            "lclavicle",
            "lhumerus",
            "lradius",
            "lwrist",
            "lhand",
        )
    )
    np.testing.assert_allclose(X[lhand], expect, atol=1e-12)


def test_vmap_jit_and_grad(sk, take):
    i = effector_index(sk, "left_fist")

    @jax.jit
    def both(batch):
        return jax.vmap(lambda p: fk(sk, p))(batch), jax.grad(lambda p: fk(sk, p)[i].sum())(
            batch[0]
        )

    X, g = both(jnp.asarray(take[100:105]))
    np.testing.assert_allclose(
        np.asarray(X), np.stack([numpy_fk(sk, p) for p in take[100:105]]), atol=1e-10
    )
    assert np.all(np.isfinite(np.asarray(g))) and np.abs(np.asarray(g)).max() > 0
    # the fist does not depend on the legs
    assert float(jnp.abs(g[sk.channel_index("ltibia.rx")])) == 0.0


def test_effectors(sk):
    assert effector_index(sk, "left_fist") == sk.joint_index("lhand")
    assert effector_index(sk, "right_fist") == sk.joint_index("rhand")
    assert arm_indices(sk, "left") == tuple(
        sk.joint_index(n) for n in ("lclavicle", "lhumerus", "lradius", "lwrist", "lhand")
    )
    with pytest.raises(JaxlrlError, match="unknown effector 'nose'") as err:
        effector_index(sk, "nose")
    assert err.value.field == "effector"
    with pytest.raises(JaxlrlError, match="side must be") as err:
        arm_indices(sk, "middle")
    assert err.value.field == "side"


def test_unknown_names_are_jaxlrl_errors_with_their_field(sk):
    for call, field in (
        (lambda: sk.joint_index("nose"), "joint"),
        (lambda: sk.bone("nose"), "bone"),
        (lambda: sk.channel_index("nose.rx"), "channel"),
    ):
        with pytest.raises(JaxlrlError, match="unknown .*'nose") as err:
            call()
        assert err.value.field == field
