"""The embedded default dataset: a procedural left-fist punching generator.

The skeleton (:func:`default_skeleton`) is CMU-style — the same 31 joints, bone names, dof
lists, axis conventions and so the same 62 channels as CMU ASF files — but every length,
direction and limit is our own round, left/right-symmetric number defined here.

Motions are built from keyframe poses (guard, and a strike per pattern) that were found
once by inverse kinematics on this skeleton (fist targets in the body frame: high = head
height, middle = chest, low = belly height with a crouch) and are stored below. Each
sequence blends guard → strike → guard with a minimum-jerk time profile; variations (by
seed) change speed, timing, amplitude, target height and small torso/lead-leg motions.
Everything is vectorised NumPy (no JAX), so 30 sequences take a few milliseconds.
"""

from __future__ import annotations

import numpy as np

from jaxlrl.errors import JaxlrlError
from jaxlrl.motion.skeleton import Bone, Skeleton

_INF = float("inf")

# (name, parent, direction, length, axis, dofs, limits)  -- left side; right side mirrored
_SPINE = [
    (
        "lowerback",
        "root",
        (0.0, 1.0, -0.05),
        2.0,
        (0, 0, 0),
        ("rx", "ry", "rz"),
        ((-20, 45), (-30, 30), (-30, 30)),
    ),
    (
        "upperback",
        "lowerback",
        (0.0, 1.0, 0.0),
        2.0,
        (0, 0, 0),
        ("rx", "ry", "rz"),
        ((-20, 45), (-30, 30), (-30, 30)),
    ),
    (
        "thorax",
        "upperback",
        (0.0, 1.0, 0.02),
        2.0,
        (0, 0, 0),
        ("rx", "ry", "rz"),
        ((-20, 45), (-30, 30), (-30, 30)),
    ),
    (
        "lowerneck",
        "thorax",
        (0.0, 1.0, 0.05),
        1.7,
        (0, 0, 0),
        ("rx", "ry", "rz"),
        ((-20, 45), (-30, 30), (-30, 30)),
    ),
    (
        "upperneck",
        "lowerneck",
        (0.0, 1.0, -0.03),
        1.7,
        (0, 0, 0),
        ("rx", "ry", "rz"),
        ((-20, 45), (-30, 30), (-30, 30)),
    ),
    (
        "head",
        "upperneck",
        (0.0, 1.0, 0.0),
        1.7,
        (0, 0, 0),
        ("rx", "ry", "rz"),
        ((-20, 45), (-30, 30), (-30, 30)),
    ),
]
_LEG = [
    ("hipjoint", "root", (0.6, -0.77, 0.2), 2.5, (0, 0, 0), (), ()),
    (
        "femur",
        "hipjoint",
        (0.34, -0.94, 0.0),
        7.5,
        (0, 0, 20),
        ("rx", "ry", "rz"),
        ((-160, 20), (-70, 70), (-60, 70)),
    ),
    ("tibia", "femur", (0.34, -0.94, 0.0), 8.0, (0, 0, 20), ("rx",), ((-10, 170),)),
    ("foot", "tibia", (0.09, -0.24, 0.97), 2.4, (-90, 0, 20), ("rx", "rz"), ((-45, 90), (-70, 20))),
    ("toes", "foot", (0.0, 0.0, 1.0), 1.2, (-90, 0, 20), ("rx",), ((-90, 20),)),
]
_ARM = [
    ("clavicle", "thorax", (0.93, 0.35, -0.08), 3.5, (0, 0, 0), ("ry", "rz"), ((-20, 10), (0, 20))),
    (
        "humerus",
        "clavicle",
        (1.0, 0.0, 0.0),
        5.6,
        (180, -30, -90),
        ("rx", "ry", "rz"),
        ((-60, 90), (-90, 90), (-90, 90)),
    ),
    ("radius", "humerus", (1.0, 0.0, 0.0), 3.7, (180, -30, -90), ("rx",), ((-10, 170),)),
    ("wrist", "radius", (1.0, 0.0, 0.0), 1.8, (0, 90, 90), ("ry",), ((-180, 0),)),
    ("hand", "wrist", (1.0, 0.0, 0.0), 0.6, (0, 90, 90), ("rx", "rz"), ((-90, 90), (-45, 45))),
    ("fingers", "hand", (1.0, 0.0, 0.0), 0.5, (0, 90, 90), ("rx",), ((0, 90),)),
    (
        "thumb",
        "wrist",
        (0.7071, 0.0, 0.7071),
        0.7,
        (-90, 45, 0),
        ("rx", "rz"),
        ((-45, 45), (-45, 45)),
    ),
]


def _mirror_limits(dofs, limits):
    out = []
    for d, (lo, hi) in zip(dofs, limits):
        out.append((lo, hi) if d == "rx" else (-hi, -lo))
    return tuple(out)


def _side(spec, s):
    out = []
    for name, parent, direc, length, axis, dofs, limits in spec:
        par = parent if parent in ("root", "thorax") else s + parent
        if s == "r":
            direc = (-direc[0], direc[1], direc[2])
            axis = (axis[0], -axis[1], -axis[2])
            limits = _mirror_limits(dofs, limits)
        out.append((s + name, par, direc, length, axis, dofs, limits))
    return out


def default_skeleton() -> Skeleton:
    """The repo's CMU-style 31-joint (30 bones + root), 62-channel skeleton (y up, +z forward)."""
    specs = _side(_LEG, "l") + _side(_LEG, "r") + _SPINE + _side(_ARM, "l") + _side(_ARM, "r")
    bones = []
    for k, (name, parent, direc, length, axis, dofs, limits) in enumerate(specs, start=1):
        d = np.asarray(direc, dtype=np.float64)
        d = d / np.linalg.norm(d)
        bones.append(
            Bone(
                id=k,
                name=name,
                parent=parent,
                direction=tuple(float(v) for v in d),
                length=float(length),
                axis=tuple(float(v) for v in axis),
                axis_order="XYZ",
                dofs=tuple(dofs),
                limits=tuple((float(lo), float(hi)) for lo, hi in limits),
            )
        )
    return Skeleton(
        name="jaxlrl-default",
        length_unit=0.45,
        angle_unit="deg",
        root_order=("tx", "ty", "tz", "rx", "ry", "rz"),
        root_axis="XYZ",
        root_position=(0.0, 0.0, 0.0),
        root_orientation=(0.0, 0.0, 0.0),
        bones=tuple(bones),
    )


#: Keyframe poses (channel name -> degrees / data units; unlisted channels are 0), found once by
#: inverse kinematics on :func:`default_skeleton` (optax Adam on the FK fist error within the
#: joint limits). Fist (body frame): guard ≈ (2.6, 25.3, 5.7) at the chin, high ≈ (1.2, 27, 12)
#: head height, middle ≈ (1.5, 22.5, 12) chest, low ≈ (1.5, 17, 10.6) with the root lowered 3.1
#: and knees bent ~97°.
_KEYFRAMES: dict[str, dict[str, float]] = {
    "guard": {
        "root.ty": 16.7,
        "lfemur.rx": -22.4,
        "lfemur.ry": -2.6,
        "lfemur.rz": -11.9,
        "ltibia.rx": 33.2,
        "lfoot.rx": -26.6,
        "lfoot.rz": -1.6,
        "rfemur.rx": -8.3,
        "rfemur.ry": -0.5,
        "rfemur.rz": 12.4,
        "rtibia.rx": 44.2,
        "rfoot.rx": -34.2,
        "rfoot.rz": 2.8,
        "lowerback.rx": 0.9,
        "lowerback.ry": -3.0,
        "lowerback.rz": 2.6,
        "upperback.rx": -2.2,
        "upperback.ry": -2.7,
        "upperback.rz": 3.9,
        "thorax.rx": -5.3,
        "thorax.ry": -2.4,
        "thorax.rz": 5.5,
        "lclavicle.ry": -1.8,
        "lclavicle.rz": 7.6,
        "lhumerus.rx": -12.1,
        "lhumerus.ry": 7.8,
        "lhumerus.rz": 74.0,
        "lradius.rx": 118.6,
        "lhand.rx": -0.4,
        "lhand.rz": 0.4,
        "rclavicle.ry": 1.8,
        "rclavicle.rz": -7.6,
        "rhumerus.rx": -12.1,
        "rhumerus.ry": -7.8,
        "rhumerus.rz": -74.0,
        "rradius.rx": 118.6,
        "rhand.rx": -0.4,
        "rhand.rz": -0.4,
    },
    "high": {
        "root.ty": 16.7,
        "root.ry": -9.6,
        "lfemur.rx": -22.4,
        "lfemur.ry": -2.6,
        "lfemur.rz": -11.9,
        "ltibia.rx": 33.2,
        "lfoot.rx": -26.6,
        "lfoot.rz": -1.6,
        "rfemur.rx": -8.3,
        "rfemur.ry": -0.5,
        "rfemur.rz": 12.4,
        "rtibia.rx": 44.2,
        "rfoot.rx": -34.2,
        "rfoot.rz": 2.8,
        "lowerback.rx": 1.7,
        "lowerback.ry": -12.6,
        "lowerback.rz": 10.9,
        "upperback.rx": -2.2,
        "upperback.ry": -12.1,
        "upperback.rz": 11.0,
        "thorax.rx": -6.7,
        "thorax.ry": -11.6,
        "thorax.rz": 11.1,
        "lclavicle.ry": -11.0,
        "lclavicle.rz": 11.5,
        "lhumerus.rx": -3.4,
        "lhumerus.ry": 7.7,
        "lhumerus.rz": 31.2,
        "lradius.rx": 14.7,
        "lhand.rx": -0.5,
        "lhand.rz": -0.1,
        "rclavicle.ry": 1.8,
        "rclavicle.rz": -7.6,
        "rhumerus.rx": -12.1,
        "rhumerus.ry": -7.8,
        "rhumerus.rz": -74.0,
        "rradius.rx": 118.6,
        "rhand.rx": -0.4,
        "rhand.rz": -0.4,
    },
    "middle": {
        "root.ty": 16.7,
        "root.ry": -11.0,
        "lfemur.rx": -22.4,
        "lfemur.ry": -2.6,
        "lfemur.rz": -11.9,
        "ltibia.rx": 33.2,
        "lfoot.rx": -26.6,
        "lfoot.rz": -1.6,
        "rfemur.rx": -8.3,
        "rfemur.ry": -0.5,
        "rfemur.rz": 12.4,
        "rtibia.rx": 44.2,
        "rfoot.rx": -34.2,
        "rfoot.rz": 2.8,
        "lowerback.rx": -2.8,
        "lowerback.ry": -13.2,
        "lowerback.rz": 9.4,
        "upperback.rx": -4.6,
        "upperback.ry": -13.1,
        "upperback.rz": 7.9,
        "thorax.rx": -7.6,
        "thorax.ry": -12.9,
        "thorax.rz": 5.7,
        "lclavicle.ry": -12.1,
        "lclavicle.rz": 3.3,
        "lhumerus.rx": -7.4,
        "lhumerus.ry": 7.9,
        "lhumerus.rz": 41.4,
        "lradius.rx": 13.5,
        "lhand.rz": -0.2,
        "rclavicle.ry": 1.8,
        "rclavicle.rz": -7.6,
        "rhumerus.rx": -12.1,
        "rhumerus.ry": -7.8,
        "rhumerus.rz": -74.0,
        "rradius.rx": 118.6,
        "rhand.rx": -0.4,
        "rhand.rz": -0.4,
    },
    "low": {
        "root.ty": 13.6,
        "root.rx": -5.6,
        "root.ry": -9.2,
        "lfemur.rx": -59.4,
        "lfemur.ry": -1.8,
        "lfemur.rz": -10.2,
        "ltibia.rx": 97.3,
        "lfoot.rx": -27.6,
        "lfoot.rz": -1.1,
        "rfemur.rx": -32.6,
        "rfemur.ry": 0.2,
        "rfemur.rz": 10.5,
        "rtibia.rx": 97.8,
        "rfoot.rx": -44.9,
        "rfoot.rz": 3.3,
        "lowerback.rx": -4.8,
        "lowerback.ry": -11.9,
        "lowerback.rz": 6.5,
        "upperback.rx": -5.7,
        "upperback.ry": -12.0,
        "upperback.rz": 4.8,
        "thorax.rx": -7.9,
        "thorax.ry": -11.6,
        "thorax.rz": 2.4,
        "lclavicle.ry": -10.5,
        "lhumerus.rx": -10.7,
        "lhumerus.ry": 8.3,
        "lhumerus.rz": 55.9,
        "lradius.rx": 17.3,
        "lhand.rx": 0.2,
        "lhand.rz": -0.3,
        "rclavicle.ry": 1.8,
        "rclavicle.rz": -7.6,
        "rhumerus.rx": -12.1,
        "rhumerus.ry": -7.8,
        "rhumerus.rz": -74.0,
        "rradius.rx": 118.6,
        "rhand.rx": -0.4,
        "rhand.rz": -0.4,
    },
    "crouch_guard": {
        "root.ty": 13.6,
        "lfemur.rx": -59.4,
        "lfemur.ry": -1.8,
        "lfemur.rz": -10.2,
        "ltibia.rx": 97.3,
        "lfoot.rx": -27.6,
        "lfoot.rz": -1.1,
        "rfemur.rx": -32.6,
        "rfemur.ry": 0.2,
        "rfemur.rz": 10.5,
        "rtibia.rx": 97.8,
        "rfoot.rx": -44.9,
        "rfoot.rz": 3.3,
        "lowerback.rx": 0.9,
        "lowerback.ry": -3.0,
        "lowerback.rz": 2.6,
        "upperback.rx": -2.2,
        "upperback.ry": -2.7,
        "upperback.rz": 3.9,
        "thorax.rx": -5.3,
        "thorax.ry": -2.4,
        "thorax.rz": 5.5,
        "lclavicle.ry": -1.8,
        "lclavicle.rz": 7.6,
        "lhumerus.rx": -12.1,
        "lhumerus.ry": 7.8,
        "lhumerus.rz": 74.0,
        "lradius.rx": 118.6,
        "lhand.rx": -0.4,
        "lhand.rz": 0.4,
        "rclavicle.ry": 1.8,
        "rclavicle.rz": -7.6,
        "rhumerus.rx": -12.1,
        "rhumerus.ry": -7.8,
        "rhumerus.rz": -74.0,
        "rradius.rx": 118.6,
        "rhand.rx": -0.4,
        "rhand.rz": -0.4,
    },
}

PATTERNS = ("high", "middle", "low")


def _key(skeleton: Skeleton, name: str) -> np.ndarray:
    v = np.zeros(skeleton.n_channels)
    for ch, x in _KEYFRAMES[name].items():
        v[skeleton.channel_index(ch)] = x
    return v


def _minjerk(u: np.ndarray) -> np.ndarray:
    u = np.clip(u, 0.0, 1.0)
    return u**3 * (10 - 15 * u + 6 * u**2)


def _bump(
    t: np.ndarray, t0: np.ndarray, t1: np.ndarray, t2: np.ndarray, t3: np.ndarray
) -> np.ndarray:
    """0 before t0, min-jerk rise to 1 at t1, hold to t2, min-jerk fall to 0 at t3."""
    up = _minjerk((t - t0) / np.maximum(t1 - t0, 1e-9))
    down = 1.0 - _minjerk((t - t2) / np.maximum(t3 - t2, 1e-9))
    return np.minimum(up, down)


def make_punching_dataset(seed: int = 0, n_variations: int = 10, n_frames: int = 40):
    """Procedural left-fist punching data: 3 patterns × ``n_variations`` sequences.

    Each sequence (≈ ``n_frames`` frames at 30 fps, lengths vary by ±10 %) goes guard → strike
    → guard; the low pattern crouches (root lowers, knees bend) around the strike.
    Variations by seed: duration, strike time, strike speed, hold, amplitude, target height,
    small torso sway. All channels stay within the skeleton's joint limits.

    Args:
      seed: NumPy seed (deterministic).
      n_variations: sequences per pattern.
      n_frames: nominal frames per sequence.

    Returns:
      :class:`jaxlrl.motion.dataset.Dataset` (labels ``pattern``, ``hand="left"``,
      ``mirrored=False``, ``source="synthetic:<pattern>:<k>"``) at 30 fps.
    """
    from jaxlrl.motion.dataset import Dataset
    from jaxlrl.motion.root import BodyFrame

    if n_variations < 1 or n_frames < 12:
        raise JaxlrlError("expected n_variations >= 1 and n_frames >= 12", field="n_frames")
    sk = default_skeleton()
    rng = np.random.default_rng(seed)
    lim = sk.channel_limits
    guard = _key(sk, "guard")
    crouch = _key(sk, "crouch_guard")
    strikes = {p: _key(sk, p) for p in PATTERNS}
    sway_idx = np.array(
        [sk.channel_index(c) for c in ("lowerback.ry", "upperback.rx", "thorax.rz", "head.ry")]
    )
    seqs, labels = [], []
    for pat in PATTERNS:
        for k in range(n_variations):
            T = int(round(n_frames * rng.uniform(0.9, 1.1)))
            t = np.arange(T, dtype=np.float64) / (T - 1)
            t_start = rng.uniform(0.08, 0.18)
            t_peak = t_start + rng.uniform(0.18, 0.28)
            t_hold = t_peak + rng.uniform(0.03, 0.08)
            t_end = min(t_hold + rng.uniform(0.3, 0.4), 0.95)
            amp = rng.uniform(0.85, 1.0)
            # target height: blend toward the neighbouring pattern's strike
            if pat == "high":
                strike = strikes["high"] + rng.uniform(-0.1, 0.25) * (
                    strikes["middle"] - strikes["high"]
                )
            elif pat == "middle":
                nb = "high" if rng.uniform() < 0.5 else "low"
                strike = strikes["middle"] + rng.uniform(0.0, 0.2) * (
                    strikes[nb] - strikes["middle"]
                )
            else:
                strike = strikes["low"] + rng.uniform(-0.1, 0.15) * (
                    strikes["middle"] - strikes["low"]
                )
            a = amp * _bump(t, t_start, t_peak, t_hold, t_end)[:, None]
            if pat == "low":
                c = _bump(t, np.array(0.0), t_peak - 0.05, t_hold + 0.05, np.array(1.0))[:, None]
                base = guard + c * (crouch - guard)
                pose = base + a * (strike - crouch)
            else:
                pose = guard + a * (strike - guard)
            phase = rng.uniform(0, 2 * np.pi, size=len(sway_idx))
            pose[:, sway_idx] += rng.uniform(0.5, 2.0) * np.sin(2 * np.pi * t[:, None] + phase)
            pose = np.clip(pose, lim[:, 0], lim[:, 1])
            seqs.append(pose)
            labels.append(
                {
                    "pattern": pat,
                    "hand": "left",
                    "mirrored": False,
                    "source": f"synthetic:{pat}:{k}",
                }
            )
    frames = [BodyFrame(0.0, np.zeros(3)) for _ in seqs]
    return Dataset.from_sequences(sk, seqs, fps=30.0, labels=labels, frames=frames)
