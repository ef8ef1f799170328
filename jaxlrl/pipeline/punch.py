"""A planned punch at the capture's speed: the greedy latent path resampled by arc length in
pose space, the GP mean pose at every sample, and a short hold at both ends (the guard
before the strike, its last pose after it).

The learners move one grid cell at a time, and one move can be several captured frame steps
of the body. Played one frame per move the punch is over in well under a second and jumps.
:func:`punch_frames` instead walks the latent path (piecewise linear between grid points),
measures how far the *body* moves along it (RMS joint displacement of the GP mean pose, the
metric of :func:`~jaxlrl.pipeline.metrics.joint_step`), and places frames at equal arc length, at
most one data frame step apart, so the exported frames move like the captured data at the
capture's frame rate. The AMC, the BVH and the GIF of a run use these frames.

Shape legend: ``T`` path states, ``F`` frames, ``D`` channels, ``J`` joints.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from jaxlrl.errors import JaxlrlError
from jaxlrl.latent import LatentModel, predict
from jaxlrl.motion import Skeleton, fk_numpy
from jaxlrl.motion.export import export_poses
from jaxlrl.motion.retime import arc_length_params, hold_ends
from jaxlrl.pipeline.metrics import data_kinematics, pose_steps
from jaxlrl.pipeline.rundir import RunDir

__all__ = [
    "GUARD_HOLD_S",
    "PunchFrames",
    "data_frame_step",
    "export_punches",
    "plan_punches",
    "punch_frames",
    "punch_summary",
    "write_exports",
]

#: Seconds the first (guard) and the last (strike) pose are held in an exported punch.
GUARD_HOLD_S = 0.25
#: Dense samples per data frame step when measuring the path's arc length.
_OVERSAMPLE = 8


class PunchFrames(NamedTuple):
    """A punch ready to play or export (numpy)."""

    latent: np.ndarray  # [F, Q] latent point of every frame (holds included)
    poses: np.ndarray  # [F, D] GP mean pose of every frame (data units)
    joints: np.ndarray  # [F, J, 3] FK joint positions of every frame
    fps: float  # the capture's frame rate
    hold: int  # frames held at each end: guard first, last pose last (F = moving + 2 * hold)
    step: float  # the data's median frame step the frames were spaced by


def _dense(latent_path: np.ndarray, node_joints: np.ndarray, step: float) -> np.ndarray:
    """Latent points along the piecewise-linear path, each segment cut into enough pieces
    that a piece moves the body about ``step / 8`` (node chord)."""
    chords = np.sqrt(np.mean(np.sum(np.diff(node_joints, axis=0) ** 2, -1), -1))
    pieces = np.clip(np.ceil(_OVERSAMPLE * chords / step), 4, 512).astype(int)
    parts = [
        a + np.linspace(0.0, 1.0, k, endpoint=False)[:, None] * (b - a)
        for a, b, k in zip(latent_path[:-1], latent_path[1:], pieces)
    ]
    return np.concatenate(parts + [latent_path[-1:]])


def _mean_pose(model: LatentModel, x: np.ndarray) -> np.ndarray:
    """GP mean pose ``[M, D]`` at ``x [M, Q]``; ``x`` is padded to a power-of-two length (at
    least 64) so paths of many lengths share a few compiled shapes."""
    x = np.asarray(x, np.asarray(model.x).dtype)
    m = len(x)
    size = max(64, 1 << (m - 1).bit_length())
    padded = np.concatenate([x, np.repeat(x[-1:], size - m, 0)])
    return np.asarray(predict(model, padded)[0], np.float64)[:m]


def punch_frames(
    model: LatentModel,
    skeleton: Skeleton,
    latent_path,
    *,
    step: float,
    fps: float,
    hold_s: float = GUARD_HOLD_S,
) -> PunchFrames:
    """Resamples a planned latent path so it plays like the capture.

    Args:
      model: the latent model the path was planned in.
      skeleton: the data's skeleton (FK of the poses).
      latent_path: ``[T, Q]`` latent points of the greedy path (``T >= 1``).
      step: the data's median frame step (:func:`~jaxlrl.pipeline.metrics.joint_step` of the
        training frames): the arc length between consecutive moving frames is at most this
        and within one frame's rounding of it.
      fps: the capture's frame rate (the frames' rate).
      hold_s: seconds of hold at each end (the first and the last pose).

    Returns:
      :class:`PunchFrames`; consecutive moving frames are equally far apart along the path in
      pose space, ``<= step`` (chord ≤ arc).

    Raises:
      JaxlrlError: an empty path, a non-positive step or frame rate.
    """
    path = np.asarray(latent_path, np.float64)
    if path.ndim != 2 or path.shape[0] < 1:
        raise JaxlrlError(f"expected a latent path of shape [T, Q], got {path.shape}", field="path")
    if not (np.isfinite(fps) and fps > 0):
        raise JaxlrlError(f"expected a positive frame rate, got {fps!r}", field="fps")
    if not (np.isfinite(step) and step > 0):
        raise JaxlrlError(f"expected a positive frame step, got {step!r}", field="step")
    if len(path) == 1:
        latent = path
    else:
        node_joints = fk_numpy(skeleton, _mean_pose(model, path))
        dense = _dense(path, node_joints, step)
        params = arc_length_params(fk_numpy(skeleton, _mean_pose(model, dense)), step)
        i0 = np.minimum(np.floor(params).astype(int), len(dense) - 2)
        w = (params - i0)[:, None]
        latent = (1.0 - w) * dense[i0] + w * dense[i0 + 1]
    poses = _mean_pose(model, latent)
    joints = np.asarray(fk_numpy(skeleton, poses))
    hold = int(round(hold_s * fps))
    return PunchFrames(
        latent=hold_ends(latent, hold),
        poses=hold_ends(poses, hold),
        joints=hold_ends(joints, hold),
        fps=float(fps),
        hold=hold,
        step=float(step),
    )


def data_frame_step(dataset) -> float:
    """The training data's median frame step (:func:`~jaxlrl.pipeline.metrics.joint_step` of the FK
    of every frame, within sequences)."""
    return data_kinematics(dataset).step


def plan_punches(model: LatentModel, dataset, result, *, hold_s: float = GUARD_HOLD_S) -> tuple:
    """:func:`punch_frames` of every task's best path in ``result`` (a
    :class:`~jaxlrl.pipeline.PlanResult`), at the data's frame rate and median frame step
    (the one ``result.kinematics`` carries; computed from ``dataset`` when it has none)."""
    kin = result.kinematics
    step = kin.step if kin is not None else data_frame_step(dataset)
    return tuple(
        punch_frames(
            model,
            dataset.skeleton,
            o.latent_path,
            step=step,
            fps=float(dataset.fps),
            hold_s=hold_s,
        )
        for o in result.outcomes
    )


def punch_summary(result, punches: tuple[PunchFrames, ...]) -> list[dict]:
    """Per task: frames, frame rate, seconds, guard hold and the moving frames' median and
    largest joint step over the data's median frame step (``summary.json``'s ``punches``)."""
    rows = []
    for task, f in zip(result.tasks, punches):
        s = pose_steps(f.joints) / f.step
        moving = s[s > 0]
        rows.append(
            {
                "name": task.name,
                "frames": int(len(f.poses)),
                "fps": float(f.fps),
                "seconds": float(len(f.poses) / f.fps),
                "hold": int(f.hold),
                "median_step_ratio": float(np.median(moving)) if moving.size else 0.0,
                "max_step_ratio": float(s.max()) if s.size else 0.0,
            }
        )
    return rows


def export_punches(exports_dir, dataset, tasks, punches: tuple[PunchFrames, ...]) -> list[str]:
    """Each task's punch as ``punch_<task>.bvh`` (and ``.amc`` for an ASF rig) in
    ``exports_dir``, in the source's units and at the capture's frame rate
    (:func:`jaxlrl.motion.export.export_poses`); returns the paths written."""
    from pathlib import Path

    exports_dir = Path(exports_dir)
    exports_dir.mkdir(parents=True, exist_ok=True)
    written: list[str] = []
    for task, frames in zip(tasks, punches):
        paths = export_poses(
            exports_dir / f"punch_{task.name}",
            dataset.skeleton,
            frames.poses,
            fps=frames.fps,
            source_fps=dataset.capture_fps,
        )
        written += [str(p) for p in paths]
    return written


def write_exports(run: RunDir, dataset, result, punches: tuple[PunchFrames, ...]) -> list[str]:
    """:func:`export_punches` into ``run``'s ``exports/``; every path is checked first
    (:meth:`RunDir.entry`): ``exports/`` or a file in it that is a symbolic link is refused.
    Returns the paths written."""
    for task in result.tasks:
        for suffix in (".amc", ".bvh"):
            run.entry(f"exports/punch_{task.name}{suffix}")
    return export_punches(run.entry("exports"), dataset, result.tasks, punches)
