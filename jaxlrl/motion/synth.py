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

from typing import NamedTuple

import numpy as np

from jaxlrl.errors import JaxlrlError
from jaxlrl.motion.dataset import Dataset
from jaxlrl.motion.root import BodyFrame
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


def default_skeleton(scale: float = 1.0) -> Skeleton:
    """The repo's CMU-style 31-joint (30 bones + root), 62-channel skeleton (y up, +z forward);
    ``scale`` multiplies every bone length (body proportions: 0.85 a smaller body)."""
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
                length=float(length) * float(scale),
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


#: Keyframe poses (``channel=value`` pairs in degrees / data units; unlisted channels are 0),
#: found by inverse kinematics on :func:`default_skeleton` (Adam on the FK fist error, clipped
#: to the joint limits; ``experiments/synth_keyframes.py`` re-solves and prints them). Fist
#: targets in inches from the pelvis (y up, +z forward; data = inches × 0.45): guard
#: (3, 19, 10) at the chin;
#: strikes on the centre line — high (-1.5, 21.5, 22.5) head height, middle (-1.5, 13, 24)
#: chest, low (-1, 7.5, 21.5) belly height with the pelvis lowered 3.1 units and the knees
#: bent ~97°. The ``*_ret`` poses are the retraction's via-points: the elbow drops and the
#: fist comes back lower and wider, at (3.5, y − 6…4, 15…16), than on the way out, so every
#: punch is a loop, not a spoke.
_KEYFRAME_TEXT: dict[str, str] = {
    "guard": (
        "root.ty=16.7 root.ry=-0.9 lfemur.rx=-22.4 lfemur.ry=-2.6 lfemur.rz=-11.9 ltibia.rx=33.2 "
        "lfoot.rx=-26.6 lfoot.rz=-1.6 rfemur.rx=-8.3 rfemur.ry=-0.5 rfemur.rz=12.4 rtibia.rx=44.2 "
        "rfoot.rx=-34.2 rfoot.rz=2.8 lowerback.rx=-5.2 lowerback.ry=-3.2 lowerback.rz=6.3 "
        "upperback.rx=-2.2 upperback.ry=-3.1 upperback.rz=3.9 thorax.rx=-5.3 thorax.ry=-3 "
        "thorax.rz=5.5 lclavicle.ry=-2.6 lclavicle.rz=5.2 lhumerus.rx=-16.5 lhumerus.ry=2.5 "
        "lhumerus.rz=78.6 lradius.rx=124 lhand.rz=-0.4 rclavicle.ry=1.8 rclavicle.rz=-7.6 "
        "rhumerus.rx=-12.1 rhumerus.ry=-7.8 rhumerus.rz=-74 rradius.rx=118.6 rhand.rx=-0.4 "
        "rhand.rz=-0.4"
    ),
    "high": (
        "root.ty=16.7 root.ry=-14.5 lfemur.rx=-22.4 lfemur.ry=-2.6 lfemur.rz=-11.9 ltibia.rx=33.2 "
        "lfoot.rx=-26.6 lfoot.rz=-1.6 rfemur.rx=-8.3 rfemur.ry=-0.5 rfemur.rz=12.4 rtibia.rx=44.2 "
        "rfoot.rx=-34.2 rfoot.rz=2.8 lowerback.rx=-13 lowerback.ry=-12.2 lowerback.rz=18.8 "
        "upperback.rx=-2.2 upperback.ry=-12.7 upperback.rz=11 thorax.rx=-6.7 thorax.ry=-12 "
        "thorax.rz=11.1 lclavicle.ry=-11.9 lclavicle.rz=8.4 lhumerus.rx=-7 lhumerus.ry=7.4 "
        "lhumerus.rz=44 lradius.rx=15.6 lhand.rz=-0.5 rclavicle.ry=1.8 rclavicle.rz=-7.6 "
        "rhumerus.rx=-12.1 rhumerus.ry=-7.8 rhumerus.rz=-74 rradius.rx=118.6 rhand.rx=-0.4 "
        "rhand.rz=-0.4"
    ),
    "middle": (
        "root.ty=16.7 root.ry=-13.8 lfemur.rx=-22.4 lfemur.ry=-2.6 lfemur.rz=-11.9 ltibia.rx=33.2 "
        "lfoot.rx=-26.6 lfoot.rz=-1.6 rfemur.rx=-8.3 rfemur.ry=-0.5 rfemur.rz=12.4 rtibia.rx=44.2 "
        "rfoot.rx=-34.2 rfoot.rz=2.8 lowerback.rx=-13.7 lowerback.ry=-13.4 lowerback.rz=13.1 "
        "upperback.rx=-4.6 upperback.ry=-14 upperback.rz=7.9 thorax.rx=-7.6 thorax.ry=-13.9 "
        "thorax.rz=5.7 lclavicle.ry=-13.4 lclavicle.rz=1.9 lhumerus.rx=-9 lhumerus.ry=8.1 "
        "lhumerus.rz=50.1 lradius.rx=14.4 lhand.rx=0.3 lhand.rz=-0.5 rclavicle.ry=1.8 "
        "rclavicle.rz=-7.6 rhumerus.rx=-12.1 rhumerus.ry=-7.8 rhumerus.rz=-74 rradius.rx=118.6 "
        "rhand.rx=-0.4 rhand.rz=-0.4"
    ),
    "low": (
        "root.ty=13.6 root.rx=-5.6 root.ry=-10.8 lfemur.rx=-59.4 lfemur.ry=-1.8 lfemur.rz=-10.2 "
        "ltibia.rx=97.3 lfoot.rx=-27.6 lfoot.rz=-1.1 rfemur.rx=-32.6 rfemur.ry=0.2 rfemur.rz=10.5 "
        "rtibia.rx=97.8 rfoot.rx=-44.9 rfoot.rz=3.3 lowerback.rx=-11.9 lowerback.ry=-12.7 "
        "lowerback.rz=8 upperback.rx=-5.7 upperback.ry=-13.1 upperback.rz=4.8 thorax.rx=-7.9 "
        "thorax.ry=-12.9 thorax.rz=2.4 lclavicle.ry=-11.8 lhumerus.rx=-12.2 lhumerus.ry=8.7 "
        "lhumerus.rz=63.6 lradius.rx=18 lhand.rx=0.5 lhand.rz=-0.6 rclavicle.ry=1.8 "
        "rclavicle.rz=-7.6 rhumerus.rx=-12.1 rhumerus.ry=-7.8 rhumerus.rz=-74 rradius.rx=118.6 "
        "rhand.rx=-0.4 rhand.rz=-0.4"
    ),
    "crouch_guard": (
        "root.ty=13.6 root.ry=-0.9 lfemur.rx=-59.4 lfemur.ry=-1.8 lfemur.rz=-10.2 ltibia.rx=97.3 "
        "lfoot.rx=-27.6 lfoot.rz=-1.1 rfemur.rx=-32.6 rfemur.ry=0.2 rfemur.rz=10.5 rtibia.rx=97.8 "
        "rfoot.rx=-44.9 rfoot.rz=3.3 lowerback.rx=-5.2 lowerback.ry=-3.2 lowerback.rz=6.3 "
        "upperback.rx=-2.2 upperback.ry=-3.1 upperback.rz=3.9 thorax.rx=-5.3 thorax.ry=-3 "
        "thorax.rz=5.5 lclavicle.ry=-2.6 lclavicle.rz=5.2 lhumerus.rx=-16.5 lhumerus.ry=2.5 "
        "lhumerus.rz=78.6 lradius.rx=124 lhand.rz=-0.4 rclavicle.ry=1.8 rclavicle.rz=-7.6 "
        "rhumerus.rx=-12.1 rhumerus.ry=-7.8 rhumerus.rz=-74 rradius.rx=118.6 rhand.rx=-0.4 "
        "rhand.rz=-0.4"
    ),
    "high_ret": (
        "root.ty=16.7 root.ry=-21.1 lfemur.rx=-22.4 lfemur.ry=-2.6 lfemur.rz=-11.9 ltibia.rx=33.2 "
        "lfoot.rx=-26.6 lfoot.rz=-1.6 rfemur.rx=-8.3 rfemur.ry=-0.5 rfemur.rz=12.4 rtibia.rx=44.2 "
        "rfoot.rx=-34.2 rfoot.rz=2.8 lowerback.rx=-20 lowerback.ry=-13.8 lowerback.rz=3.3 "
        "upperback.rx=-2.2 upperback.ry=-5.6 upperback.rz=11 thorax.rx=-6.7 thorax.ry=1.3 "
        "thorax.rz=11.1 lclavicle.ry=4.7 lhumerus.rx=-15.9 lhumerus.ry=15.2 lhumerus.rz=78.1 "
        "lradius.rx=68.7 lhand.rx=-2.5 lhand.rz=-5.1 rclavicle.ry=1.8 rclavicle.rz=-7.6 "
        "rhumerus.rx=-12.1 rhumerus.ry=-7.8 rhumerus.rz=-74 rradius.rx=118.6 rhand.rx=-0.4 "
        "rhand.rz=-0.4"
    ),
    "middle_ret": (
        "root.ty=16.7 root.ry=-0.9 lfemur.rx=-22.4 lfemur.ry=-2.6 lfemur.rz=-11.9 ltibia.rx=33.2 "
        "lfoot.rx=-26.6 lfoot.rz=-1.6 rfemur.rx=-8.3 rfemur.ry=-0.5 rfemur.rz=12.4 rtibia.rx=44.2 "
        "rfoot.rx=-34.2 rfoot.rz=2.8 lowerback.rx=-20 lowerback.ry=-20.9 lowerback.rz=-26.2 "
        "upperback.rx=-4.6 upperback.ry=-9 upperback.rz=7.9 thorax.rx=-7.6 thorax.ry=-5.8 "
        "thorax.rz=5.7 lclavicle.ry=-2.7 lhumerus.rx=-19.3 lhumerus.ry=0.6 lhumerus.rz=84.6 "
        "lradius.rx=60 lhand.rz=-5.7 rclavicle.ry=1.8 rclavicle.rz=-7.6 rhumerus.rx=-12.1 "
        "rhumerus.ry=-7.8 rhumerus.rz=-74 rradius.rx=118.6 rhand.rx=-0.4 rhand.rz=-0.4"
    ),
    "low_ret": (
        "root.ty=13.6 root.rx=-5.6 root.ry=-3.8 lfemur.rx=-59.4 lfemur.ry=-1.8 lfemur.rz=-10.2 "
        "ltibia.rx=97.3 lfoot.rx=-27.6 lfoot.rz=-1.1 rfemur.rx=-32.6 rfemur.ry=0.2 rfemur.rz=10.5 "
        "rtibia.rx=97.8 rfoot.rx=-44.9 rfoot.rz=3.3 lowerback.rx=-20 lowerback.ry=-14.6 "
        "lowerback.rz=-21.1 upperback.rx=-5.7 upperback.ry=-6 upperback.rz=4.8 thorax.rx=-7.9 "
        "thorax.ry=-3.7 thorax.rz=2.4 lclavicle.ry=-0.2 lhumerus.rx=-26.8 lhumerus.ry=5.2 "
        "lhumerus.rz=87 lradius.rx=47.8 lhand.rx=0.6 lhand.rz=-4.1 rclavicle.ry=1.8 "
        "rclavicle.rz=-7.6 rhumerus.rx=-12.1 rhumerus.ry=-7.8 rhumerus.rz=-74 rradius.rx=118.6 "
        "rhand.rx=-0.4 rhand.rz=-0.4"
    ),
}

PATTERNS = ("high", "middle", "low")


def keyframe(skeleton: Skeleton, name: str) -> np.ndarray:
    """Keyframe ``name`` as a ``[D]`` channel vector."""
    v = np.zeros(skeleton.n_channels)
    for pair in _KEYFRAME_TEXT[name].split():
        ch, x = pair.split("=")
        v[skeleton.channel_index(ch)] = float(x)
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


def _retract_bump(t: np.ndarray, t2: np.ndarray, t3: np.ndarray) -> np.ndarray:
    """sin²-shaped bump over the retraction ``[t2, t3]``, peaking (1) half-way back."""
    u = np.clip((t - t2) / np.maximum(t3 - t2, 1e-9), 0.0, 1.0)
    return np.sin(np.pi * u) ** 2


class _Keys(NamedTuple):
    guard: np.ndarray  # [D]
    crouch: np.ndarray  # [D] guard upper body on crouched legs
    strike: dict  # pattern -> [D]
    retract: dict  # pattern -> [D] offset of the retraction via-point from the straight line


def _keys(sk: Skeleton) -> _Keys:
    guard, crouch = keyframe(sk, "guard"), keyframe(sk, "crouch_guard")
    strike = {p: keyframe(sk, p) for p in PATTERNS}
    retract = {}
    for p in PATTERNS:
        base = crouch if p == "low" else guard
        retract[p] = keyframe(sk, f"{p}_ret") - (base + 0.5 * (strike[p] - base))
    return _Keys(guard, crouch, strike, retract)


def _strike_pose(rng, pat: str, strike: dict) -> np.ndarray:
    """A variation's strike: blended toward the neighbouring pattern's (target height)."""
    if pat == "high":
        return strike["high"] + rng.uniform(-0.1, 0.25) * (strike["middle"] - strike["high"])
    if pat == "middle":
        nb = "high" if rng.uniform() < 0.5 else "low"
        return strike["middle"] + rng.uniform(0.0, 0.2) * (strike[nb] - strike["middle"])
    return strike["low"] + rng.uniform(-0.1, 0.15) * (strike["middle"] - strike["low"])


def _sequence(rng, pat: str, keys: _Keys, n_frames: int, sway_idx: np.ndarray) -> np.ndarray:
    """One guard → strike → (lower, elbow-dropped) retraction → guard sequence ``[T, D]``."""
    T = int(round(n_frames * rng.uniform(0.9, 1.1)))
    t = np.arange(T, dtype=np.float64) / (T - 1)
    t_start = rng.uniform(0.08, 0.18)
    t_peak = t_start + rng.uniform(0.18, 0.28)
    t_hold = t_peak + rng.uniform(0.03, 0.08)
    t_end = min(t_hold + rng.uniform(0.3, 0.4), 0.95)
    amp = rng.uniform(0.85, 1.0)
    strike = _strike_pose(rng, pat, keys.strike)
    a = amp * _bump(t, t_start, t_peak, t_hold, t_end)[:, None]
    loop = amp * rng.uniform(0.7, 1.0) * _retract_bump(t, t_hold, t_end)[:, None]
    if pat == "low":
        c = _bump(t, np.array(0.0), t_peak - 0.05, t_hold + 0.05, np.array(1.0))[:, None]
        pose = keys.guard + c * (keys.crouch - keys.guard) + a * (strike - keys.crouch)
    else:
        pose = keys.guard + a * (strike - keys.guard)
    pose = pose + loop * keys.retract[pat]
    phase = rng.uniform(0, 2 * np.pi, size=len(sway_idx))
    pose[:, sway_idx] += rng.uniform(0.5, 2.0) * np.sin(2 * np.pi * t[:, None] + phase)
    return pose


def make_punching_dataset(
    seed: int = 0,
    n_variations: int = 10,
    n_frames: int = 40,
    *,
    scale: float = 1.0,
    speed: float = 1.0,
):
    """Procedural left-fist punching data: 3 patterns × ``n_variations`` sequences.

    Each sequence (≈ ``n_frames`` frames at 30 fps, lengths vary by ±10 %) goes guard → strike
    → guard; the strike and the retraction follow different paths (on the way back the elbow
    drops and the fist passes lower), so each punch is a loop. The low pattern crouches
    (root lowers, knees bend) around the strike. Variations by seed: duration, strike time,
    strike speed, hold, amplitude, target height, retraction depth, small torso sway. All
    channels stay within the skeleton's joint limits.

    Args:
      seed: NumPy seed (deterministic).
      n_variations: sequences per pattern.
      n_frames: nominal frames per sequence (at ``speed`` 1).
      scale: body size: every bone length and the root's translation × ``scale``.
      speed: how fast the punches are performed: each sequence takes ``1 / speed`` of the
        time (``round(n_frames / speed)`` nominal frames at the same 30 fps).

    Returns:
      :class:`jaxlrl.motion.dataset.Dataset` (labels ``pattern``, ``hand="left"``,
      ``mirrored=False``, ``source="synthetic:<pattern>:<k>"``) at 30 fps.
    """
    for name, v in (("scale", scale), ("speed", speed)):
        if not (np.isfinite(v) and v > 0):
            raise JaxlrlError(f"expected a positive number, got {v!r}", field=name)
    n_frames = int(round(n_frames / speed))
    if n_variations < 1 or n_frames < 12:
        raise JaxlrlError("expected n_variations >= 1 and n_frames / speed >= 12", field="n_frames")
    sk = default_skeleton(scale)
    rng = np.random.default_rng(seed)
    lim = sk.channel_limits
    keys = _keys(sk)
    sway = ("lowerback.ry", "upperback.rx", "thorax.rz", "head.ry")
    sway_idx = np.array([sk.channel_index(c) for c in sway])
    trans = [sk.channel_index(f"root.t{a}") for a in "xyz"]
    seqs, labels = [], []
    for pat in PATTERNS:
        for k in range(n_variations):
            pose = np.clip(_sequence(rng, pat, keys, n_frames, sway_idx), lim[:, 0], lim[:, 1])
            if scale != 1.0:
                pose[:, trans] *= scale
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
