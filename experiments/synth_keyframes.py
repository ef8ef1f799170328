"""Re-solves the embedded generator's keyframe poses by inverse kinematics and prints them.

The fist targets are stated in inches from the pelvis (y up, +z forward; the skeleton's ASF
``length 0.45``), the frame the paper's boxes are read in (README, "The paper's
coordinates"). Each keyframe starts from the generator's current one, so a rerun on the
committed code reproduces the committed table up to the 0.1° rounding.

    python experiments/synth_keyframes.py > keyframes.txt   # then paste over _KEYFRAME_TEXT
"""

import textwrap

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np

from jaxlrl import motion
from jaxlrl.motion import synth

#: Upper-body channels the solver may move (legs and pelvis height stay as keyed).
FREE = (
    "root.ry",
    "lowerback.rx",
    "lowerback.ry",
    "lowerback.rz",
    "upperback.ry",
    "thorax.ry",
    "lclavicle.ry",
    "lclavicle.rz",
    "lhumerus.rx",
    "lhumerus.ry",
    "lhumerus.rz",
    "lradius.rx",
    "lwrist.ry",
    "lhand.rx",
    "lhand.rz",
)
#: keyframe -> (fist target, inches from the pelvis; elbow height cap or None; reg weight)
TARGETS = {
    "guard": ((3.0, 19.0, 10.0), None, 1e-4),
    "high": ((-1.5, 21.5, 22.5), None, 1e-4),
    "middle": ((-1.5, 13.0, 24.0), None, 1e-4),
    "low": ((-1.0, 7.5, 21.5), None, 1e-4),
    "high_ret": ((3.5, 16.0, 16.0), 9.0, 1e-3),
    "middle_ret": ((3.5, 9.5, 16.0), 4.0, 1e-3),
    "low_ret": ((3.5, 4.0, 15.0), 2.5, 1e-3),
}
LEG_PREFIXES = ("lfemur", "ltibia", "lfoot", "rfemur", "rtibia", "rfoot")


def main() -> None:
    sk = synth.default_skeleton()
    fist = motion.effector_index(sk, "left_fist")
    elbow = sk.joint_index("lhumerus")
    scale = 1.0 / sk.length_unit
    poses = {}
    for name, (target, elbow_max, reg) in TARGETS.items():
        below = None if elbow_max is None else (elbow, elbow_max)
        pose, loss = motion.solve_ik(
            sk, synth.keyframe(sk, name), FREE, fist, target, scale=scale, below=below, reg=reg
        )
        poses[name] = pose
        print(f"# {name}: loss {loss:.3g}")
    # the crouched guard: the guard's upper body on the low strike's legs and pelvis height
    crouch = poses["guard"].copy()
    legs = [
        i
        for i, c in enumerate(sk.channel_names)
        if c.split(".")[0] in LEG_PREFIXES or c in ("root.ty", "root.rx")
    ]
    crouch[legs] = synth.keyframe(sk, "crouch_guard")[legs]
    poses["crouch_guard"] = crouch
    lim = sk.channel_limits
    print("_KEYFRAME_TEXT: dict[str, str] = {")
    for name in (
        "guard",
        "high",
        "middle",
        "low",
        "crouch_guard",
        "high_ret",
        "middle_ret",
        "low_ret",
    ):
        p = np.clip(np.round(poses[name], 1), lim[:, 0], lim[:, 1])
        body = " ".join(f"{c}={v:g}" for c, v in zip(sk.channel_names, p) if v != 0.0)
        lines = textwrap.wrap(body, 88)
        print(f'    "{name}": (')
        for k, line in enumerate(lines):
            print(f'        "{line}{" " if k < len(lines) - 1 else ""}"')
        print("    ),")
    print("}")


if __name__ == "__main__":
    main()
