"""Punch segmentation of continuous boxing takes.

A punch is a peak of wrist extension: the fist (hand segment end) far from the shoulder
(clavicle end), in front of the body. Each peak is cut at the extension minima on either
side (guard → strike → guard), labelled by hand and height, and the cut sequences are
resampled (120 → 30 fps), expressed in their body frame and (optionally) mirrored so that
right-hand punches become left-hand ones.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from jaxlrl.errors import JaxlrlError
from jaxlrl.motion.dataset import Dataset
from jaxlrl.motion.fk import fk_numpy
from jaxlrl.motion.rig import arm_length as rig_arm_length
from jaxlrl.motion.rig import effector_index, shoulder_joint
from jaxlrl.motion.root import root_heading, to_body_frame
from jaxlrl.motion.skeleton import Skeleton, mirror_poses


class Punch(NamedTuple):
    """One punch found in a take (frame indices at the take's native rate)."""

    hand: str  # "left" | "right"
    height: str  # "high" | "middle" | "low"
    start: int  # first frame (guard)
    end: int  # last frame, exclusive
    take: str  # take name (file stem) or ""
    peak: int = -1  # strike frame


@dataclasses.dataclass(frozen=True)
class SegmentConfig:
    """Static settings of :func:`segment_punches` (times in seconds, lengths in arm lengths).

    Attributes:
      ext_threshold: minimum peak extension |fist − shoulder| / arm length.
      fwd_threshold: minimum forward (body +z) reach of the fist at the peak / arm length.
      prominence: minimum rise of the extension from the guard minimum before the peak.
      min_gap: minimum time between two peaks of the same hand.
      max_half: longest guard→strike (and strike→guard) half of a cut.
      smooth: moving-average window for the extension signal.
      high_min: fist height above (median shoulder height + this·arm length) -> "high"
        (head level).
      low_max: fist height below (median shoulder height + this·arm length) -> "low".
      crouch_drop: pelvis (root above the floor) lowered by more than this fraction
        of its median height and the fist not high -> "low".
      facing: the body frame forward reach is measured in, at each frame
        (:func:`forward_reach`: ``"either"``, ``"pelvis"`` or ``"shoulders"``).
    """

    ext_threshold: float = 0.78
    fwd_threshold: float = 0.5
    prominence: float = 0.22
    min_gap: float = 0.3
    max_half: float = 0.6
    smooth: float = 0.04
    high_min: float = 0.1
    low_max: float = -0.45
    crouch_drop: float = 0.1
    facing: str = "either"


#: The body frames forward reach is measured in (:func:`forward_reach`).
FACINGS = ("either", "pelvis", "shoulders")


def body_heading(skeleton: Skeleton, X: np.ndarray, poses: np.ndarray, facing: str) -> np.ndarray:
    """Heading per frame ``[N]`` (radians about +y, 0 = +z) of the body at that moment:
    ``"pelvis"``: the root's forward axis (:func:`~jaxlrl.motion.root_heading`);
    ``"shoulders"``: (left − right shoulder) × up.

    Args:
      skeleton: the rig.
      X: ``[N, J, 3]`` FK joint positions of ``poses``.
      poses: ``[N, D]`` the frames.
      facing: ``"pelvis"`` or ``"shoulders"``.
    """
    if facing == "pelvis":
        return root_heading(skeleton, poses)
    if facing != "shoulders":
        raise JaxlrlError(f"expected 'pelvis' or 'shoulders', got {facing!r}", field="facing")
    line = X[:, shoulder_joint(skeleton, "left")] - X[:, shoulder_joint(skeleton, "right")]
    return np.arctan2(-line[:, 2], line[:, 0])  # (l − r) × +y = (−l_z, 0, l_x)


def _rel(skeleton: Skeleton, X: np.ndarray, th: np.ndarray, side: str) -> np.ndarray:
    """(fist − shoulder) rotated by −θ about y (into the frame facing θ), [N, 3]."""
    d = X[:, effector_index(skeleton, f"{side}_fist")] - X[:, shoulder_joint(skeleton, side)]
    c, s = np.cos(th), np.sin(th)
    return np.stack([c * d[:, 0] - s * d[:, 2], d[:, 1], s * d[:, 0] + c * d[:, 2]], axis=1)


def forward_reach(
    skeleton: Skeleton, X: np.ndarray, poses: np.ndarray, side: str, facing: str = "either"
) -> tuple[np.ndarray, np.ndarray]:
    """``(|fist − shoulder| [N], forward reach [N])`` in data units, the reach measured in
    the body's frame of each moment: along the pelvis's facing, the shoulders' facing, or
    (``"either"``) the larger of the two, so a strike in front of the body counts however
    the stance has turned and whether the pelvis or the shoulders face it (a bladed stance
    whose shoulders square up to the punch)."""
    if facing not in FACINGS:
        raise JaxlrlError(f"expected one of {', '.join(FACINGS)}, got {facing!r}", field="facing")
    kinds = ("pelvis", "shoulders") if facing == "either" else (facing,)
    rels = [_rel(skeleton, X, body_heading(skeleton, X, poses, k), side) for k in kinds]
    return np.linalg.norm(rels[0], axis=1), np.max([r[:, 2] for r in rels], axis=0)


def arm_length(skeleton: Skeleton, side: str) -> float:
    """Rest length of the arm, shoulder to fist (data units; CMU: humerus + radius + wrist +
    hand), on any rig (:func:`jaxlrl.motion.rig.arm_length`)."""
    return rig_arm_length(skeleton, side)


def punch_signals(
    skeleton: Skeleton, poses, fps: float = 120.0, cfg: SegmentConfig = SegmentConfig()
) -> dict:
    """Per-frame signals used by the segmenter (also drawn by ``plot_segmentation``).

    Lengths are in arm lengths and times in seconds, so the same settings serve any unit,
    scale and frame rate.

    Returns dict with, per side ``"left"``/``"right"``: ``ext`` [N], ``fwd`` [N], ``height`` [N]
    (fist minus shoulder height, arm lengths), ``fist_y`` [N] (data units); ``root_y`` [N]
    (data units) and ``pelvis`` [N] (root height above the floor: the median over frames of
    the lowest joint, so the file's origin does not matter).
    """
    poses = np.asarray(poses, dtype=np.float64)
    X = fk_numpy(skeleton, poses)
    w = max(1, int(round(cfg.smooth * fps)))
    ker = np.ones(w) / w
    floor = float(np.median(X[:, :, 1].min(axis=1)))  # the take's lowest joint, typically
    out = {"root_y": X[:, 0, 1], "pelvis": X[:, 0, 1] - floor}
    for side in ("left", "right"):
        arm = arm_length(skeleton, side)
        ext, fwd = (v / arm for v in forward_reach(skeleton, X, poses, side, cfg.facing))
        if w > 1:
            ext = np.convolve(np.pad(ext, (w // 2, w - 1 - w // 2), mode="edge"), ker, mode="valid")
        sh_y = X[:, shoulder_joint(skeleton, side), 1]
        fist_y = X[:, effector_index(skeleton, f"{side}_fist"), 1]
        height = (fist_y - np.median(sh_y)) / arm
        out[side] = {"ext": ext, "fwd": fwd, "height": height, "fist_y": fist_y}
    return out


class Candidate(NamedTuple):
    """A peak of the extension signal the segmenter looked at (native frames)."""

    hand: str
    peak: int
    ext: float  # extension at the peak (arm lengths)
    fwd: float  # forward reach at the peak (arm lengths)
    accepted: bool
    reason: str  # why it was rejected ("" when accepted)


def segment_punches(
    skeleton: Skeleton,
    poses,
    fps: float = 120.0,
    *,
    take: str = "",
    cfg: SegmentConfig = SegmentConfig(),
    signals: dict | None = None,
) -> list[Punch]:
    """Find punches in a continuous take.

    Args:
      skeleton: the take's skeleton (any rig: fists and shoulders found by
        :mod:`jaxlrl.motion.rig`).
      poses: [N, D] the take.
      fps: its frame rate.
      take: name stored in each :class:`Punch`.
      cfg: thresholds (see :class:`SegmentConfig`).
      signals: precomputed :func:`punch_signals` output (optional).

    Returns:
      punches sorted by strike frame.
    """
    return segment_report(skeleton, poses, fps, take=take, cfg=cfg, signals=signals)[0]


#: Peaks of the extension below this (arm lengths) are not reported as candidates.
REPORT_FLOOR = 0.5


def segment_report(
    skeleton: Skeleton,
    poses,
    fps: float = 120.0,
    *,
    take: str = "",
    cfg: SegmentConfig = SegmentConfig(),
    signals: dict | None = None,
) -> tuple[list[Punch], list[Candidate]]:
    """:func:`segment_punches` plus every candidate it looked at and why it was rejected.

    A candidate is a frame where a hand's extension is the largest within ``min_gap`` on
    both sides and at least :data:`REPORT_FLOOR` arm lengths. Rejection reasons:
    ``"extension < ext_threshold"``, ``"forward reach < fwd_threshold"``, ``"plateau
    (same peak)"``, ``"rise from guard < prominence"``, ``"cut at the take's edge"``.

    Returns:
      ``(punches sorted by strike frame, candidates sorted by frame)``.
    """
    poses = np.asarray(poses, dtype=np.float64)
    if poses.ndim != 2 or poses.shape[1] != skeleton.n_channels:
        raise JaxlrlError(
            f"expected poses [N, {skeleton.n_channels}], got {poses.shape}", field="poses"
        )
    sig = signals if signals is not None else punch_signals(skeleton, poses, fps, cfg)
    N = len(poses)
    gap = max(1, int(round(cfg.min_gap * fps)))
    half = max(2, int(round(cfg.max_half * fps)))
    pelvis = sig.get("pelvis", sig["root_y"])
    pelvis_med = float(np.median(pelvis))
    found: list[Punch] = []
    seen: list[Candidate] = []
    for side in ("left", "right"):
        ext, fwd, hgt = sig[side]["ext"], sig[side]["fwd"], sig[side]["height"]
        cand = []
        for t in range(1, N - 1):
            lo, hi = max(0, t - gap), min(N, t + gap + 1)
            if ext[t] < ext[lo:hi].max() or ext[t] < REPORT_FLOOR:
                continue
            if ext[t] == ext[t - 1]:  # a flat top (a held pose) is one peak: its first frame
                continue

            def reject(why, t=t, side=side, ext=ext, fwd=fwd):
                seen.append(Candidate(side, t, float(ext[t]), float(fwd[t]), False, why))

            if ext[t] < cfg.ext_threshold:
                reject("extension < ext_threshold")
                continue
            if fwd[t] < cfg.fwd_threshold:
                reject("forward reach < fwd_threshold")
                continue
            if cand and t - cand[-1] <= gap:  # plateau: keep the first
                reject("plateau (same peak)")
                continue
            s0 = max(0, t - half)
            start = s0 + int(np.argmin(ext[s0 : t + 1]))
            e1 = min(N, t + half + 1)
            end = t + int(np.argmin(ext[t:e1])) + 1
            if start >= t or end - 1 <= t:
                reject("cut at the take's edge")
                continue
            if ext[t] - ext[start] < cfg.prominence:
                reject("rise from guard < prominence")
                continue
            cand.append(t)
            seen.append(Candidate(side, t, float(ext[t]), float(fwd[t]), True, ""))
            crouch = pelvis[t] < pelvis_med * (1 - cfg.crouch_drop)
            height = _height_class(float(hgt[t]), bool(crouch), cfg)
            found.append(Punch(side, height, start, end, take, t))
    return sorted(found, key=lambda p: p.peak), sorted(seen, key=lambda c: c.peak)


def _no_punch_message(skeleton: Skeleton, takes, cfg: SegmentConfig) -> str:
    """Why no take held a punch: the takes, their candidate peaks and the fullest one."""
    names = ", ".join(str(t) for t, _, _ in takes)
    seen = [c for t, p, f in takes for c in segment_report(skeleton, p, f, take=t, cfg=cfg)[1]]
    if not seen:
        return (
            f"no punches found in the given takes ({names}): no fist extension peak reaches "
            f"{REPORT_FLOOR:g} arm lengths"
        )
    best = max(seen, key=lambda c: c.ext)
    return (
        f"no punches found in the given takes ({names}): {len(seen)} candidate peak(s), all "
        f"rejected; the fullest extends {best.ext:.2f} arm lengths ({best.hand}, frame "
        f"{best.peak}: {best.reason}; a punch needs extension >= {cfg.ext_threshold:g} and "
        f"forward reach >= {cfg.fwd_threshold:g}). `jaxlrl inspect` shows every candidate"
    )


def _height_class(h_t: float, crouch: bool, cfg: SegmentConfig) -> str:
    """A punch's height label from the fist height at the strike ``h_t`` (a crouched
    pelvis makes a middle punch low)."""
    if h_t < cfg.low_max or (crouch and h_t < cfg.high_min):
        return "low"
    if h_t > cfg.high_min:
        return "high"
    return "middle"


def count_punches(punches: Sequence[Punch]) -> dict[str, dict[str, int]]:
    """Counts by hand × height: ``{"left": {"high": n, ...}, "right": {...}}``."""
    out = {h: dict.fromkeys(("high", "middle", "low"), 0) for h in ("left", "right")}
    for p in punches:
        out[p.hand][p.height] += 1
    return out


def resample(poses, fps_in: float, fps_out: float) -> np.ndarray:
    """Linear resampling of ``poses [T, D]`` from ``fps_in`` to ``fps_out``.

    Angles must be unwrapped first (no ±180° jumps).
    """
    poses = np.asarray(poses, dtype=np.float64)
    T = len(poses)
    if T < 2 or fps_in == fps_out:
        return poses.copy()
    dur = (T - 1) / fps_in
    n = int(np.floor(dur * fps_out + 1e-9)) + 1
    t_out = np.arange(n) / fps_out
    t_in = np.arange(T) / fps_in
    return np.stack([np.interp(t_out, t_in, poses[:, d]) for d in range(poses.shape[1])], axis=1)


def punches_dataset(
    skeleton: Skeleton,
    takes: Sequence[tuple[str, np.ndarray, float]],
    *,
    fps: float = 30.0,
    mirror: bool = True,
    cfg: SegmentConfig = SegmentConfig(),
    file: str | None = None,
):
    """Segment continuous takes of one rig into a punch :class:`~jaxlrl.motion.Dataset`.

    Args:
      skeleton: the rig.
      takes: ``(name, poses [N, D] with unwrapped root angles, frame rate)`` per take.
      fps: output frame rate.
      mirror: mirror right-hand punches onto the left side (labels get ``mirrored: True``,
        ``hand: "left"``); otherwise keep them as right-hand sequences.
      cfg: segmenter settings.
      file: named in the error when no punch is found.
    """
    seqs, labels, frames = [], [], []
    for take, poses, source_fps in takes:
        for p in segment_punches(skeleton, poses, source_fps, take=take, cfg=cfg):
            seg = resample(poses[p.start : p.end], source_fps, fps)
            mirrored = mirror and p.hand == "right"
            if mirrored:
                seg = mirror_poses(skeleton, seg)
            body, fr = to_body_frame(skeleton, seg)
            seqs.append(body)
            frames.append(fr)
            labels.append(
                {
                    "pattern": p.height,
                    "hand": "left" if mirrored else p.hand,
                    "mirrored": bool(mirrored),
                    "source": f"{take}:{p.start}-{p.end}@{source_fps:g}fps ({p.hand})",
                }
            )
    if not seqs:
        raise JaxlrlError(_no_punch_message(skeleton, takes, cfg), file=file)
    rates = sorted({float(r) for _, _, r in takes})
    return Dataset.from_sequences(
        skeleton, seqs, fps=fps, labels=labels, frames=frames, source_fps=rates[-1]
    )
