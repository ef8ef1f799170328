"""A CMU take re-rigged as another BVH rig (the test and ``bvh_rerig.py`` input; not an
algorithm): Mixamo-style joint names, centimetres, ``Zrotation Xrotation Yrotation`` on every
joint, a lower frame rate, optionally z-up. Written here from the ASF local rotations with
SciPy's Euler fit, independently of :mod:`jaxlrl.motion.rig` (which reads it back)."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from jaxlrl.motion import fk_tables, local_rotations

#: CMU bone -> the re-rig's joint name. A BVH joint sits at its CMU bone's START: LeftHand
#: (CMU lhand) at the wrist, LeftHandIndex1 (CMU lfingers) at CMU's fist (lhand's end), the
#: hand's end the BVH reader picks by default (:func:`jaxlrl.motion.rig.hand_end`).
NAMES = {"root": "mixamorig:Hips"}
for _s, _S in (("l", "Left"), ("r", "Right")):
    NAMES.update(
        {
            f"{_s}hipjoint": f"mixamorig:{_S}HipJoint",
            f"{_s}femur": f"mixamorig:{_S}UpLeg",
            f"{_s}tibia": f"mixamorig:{_S}Leg",
            f"{_s}foot": f"mixamorig:{_S}Foot",
            f"{_s}toes": f"mixamorig:{_S}ToeBase",
            f"{_s}clavicle": f"mixamorig:{_S}Shoulder",
            f"{_s}humerus": f"mixamorig:{_S}Arm",
            f"{_s}radius": f"mixamorig:{_S}ForeArm",
            f"{_s}wrist": f"mixamorig:{_S}WristTwist",
            f"{_s}hand": f"mixamorig:{_S}Hand",
            f"{_s}fingers": f"mixamorig:{_S}HandIndex1",
            f"{_s}thumb": f"mixamorig:{_S}HandThumb1",
        }
    )
NAMES.update(
    {
        "lowerback": "mixamorig:Spine",
        "upperback": "mixamorig:Spine1",
        "thorax": "mixamorig:Spine2",
        "lowerneck": "mixamorig:Neck",
        "upperneck": "mixamorig:Neck1",
        "head": "mixamorig:Head",
    }
)
#: CMU data units -> cm (ASF length 0.45: inches = units / 0.45).
CM = 2.54 / 0.45


def _fmt(v) -> str:
    return " ".join(f"{x:.10g}" for x in v)


#: y-up -> z-up (a quarter turn about x: +y -> +z, +z -> -y): a Blender-style rig.
Z_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


#: CMU data units -> other BVH units (inches = units / 0.45).
UNITS = {"cm": CM, "m": CM / 100.0, "inch": 1.0 / 0.45}


def write_rerigged_bvh(
    path,
    sk,
    poses,
    *,
    step: int = 2,
    fps: float = 120.0,
    z_up=False,
    unit: str = "cm",
    order: str = "ZXY",
    names: dict | None = None,
    header_offset: int = 0,
):
    """CMU poses as a BVH of another rig: joints renamed (``names``, default :data:`NAMES`),
    lengths in ``unit`` (:data:`UNITS`), every joint's rotation channels listed in ``order``
    (``"ZXY"``: ``Zrotation Xrotation Yrotation``, R = Rz·Rx·Ry) fitted to the ASF local
    rotation C·M·C⁻¹, every ``step``-th frame (120 -> 60 fps); ``z_up``: the whole rig
    turned by :data:`Z_UP` (offsets B·o, rotations B·R·Bᵀ, root B·t); ``header_offset``: the
    ``Frames:`` header says that many frames more than the rows (a header off by one).
    Returns the frames written (CMU poses)."""
    names_map = NAMES if names is None else names
    k = UNITS[unit]
    poses = np.asarray(poses)[::step]
    tab = fk_tables(sk)
    B = Z_UP if z_up else np.eye(3)
    L = B @ np.asarray(local_rotations(sk, poses)) @ B.T  # [N, J, 3, 3]
    offsets, root_position = tab.offsets @ B.T, B @ tab.root_position
    N, J = L.shape[:2]
    # file order e.g. Z X Y -> R = Rz·Rx·Ry = extrinsic rotations y, x, z applied in turn
    ext = order[::-1].lower()
    ang = np.rad2deg(Rotation.from_matrix(L.reshape(-1, 3, 3)).as_euler(ext)).reshape(N, J, 3)
    in_file = np.unwrap(ang[..., ::-1], period=360.0, axis=0)
    rot_channels = " ".join(f"{a}rotation" for a in order)
    out, walk = _hierarchy(sk, offsets * k, root_position * k, names_map, rot_channels)
    trans = poses[:, tab.trans_idx] @ B.T * k
    rows = np.concatenate([trans, in_file[:, walk].reshape(N, -1)], axis=1)
    out += ["MOTION", f"Frames: {N + header_offset}", f"Frame Time: {step / fps:.10g}"]
    out += [_fmt(r) for r in rows]
    path.write_text("\n".join(out) + "\n")
    return poses


def _hierarchy(sk, offsets, root_position, names_map, rot_channels) -> tuple[list[str], list]:
    """The HIERARCHY lines of the re-rig (offsets in its unit) and the joints in file order."""
    joint_names, parents = sk.joint_names, sk.parents
    kids: dict[int, list[int]] = {}
    for j, p in enumerate(parents):
        kids.setdefault(p, []).append(j)
    out, walk = ["HIERARCHY"], []
    stack = [(0, 0, False)]
    while stack:
        j, depth, closing = stack.pop()
        ind = "\t" * depth
        if closing:
            if not kids.get(j):
                out += [
                    f"{ind}\tEnd Site",
                    f"{ind}\t{{",
                    f"{ind}\t\tOFFSET {_fmt(offsets[j])}",
                    f"{ind}\t}}",
                ]
            out.append(ind + "}")
            continue
        walk.append(j)
        if j == 0:
            out += [
                f"ROOT {names_map['root']}",
                "{",
                f"\tOFFSET {_fmt(root_position)}",
                f"\tCHANNELS 6 Xposition Yposition Zposition {rot_channels}",
            ]
        else:
            out += [
                f"{ind}JOINT {names_map[joint_names[j]]}",
                ind + "{",
                f"{ind}\tOFFSET {_fmt(offsets[parents[j]])}",
                f"{ind}\tCHANNELS 3 {rot_channels}",
            ]
        stack.append((j, depth, True))
        stack.extend((c, depth + 1, False) for c in reversed(kids.get(j, [])))
    return out, walk
