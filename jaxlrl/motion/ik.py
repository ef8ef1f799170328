"""Inverse kinematics for one effector: projected Adam on the FK error, within joint limits.

Used once to find the embedded generator's keyframe poses (``experiments/synth_keyframes.py``)
from fist targets stated in inches from the pelvis. Minimises

    ‖(x_e(p) − x_root(p)) · s − target‖² + reg ‖p − p₀‖² + [max(0, (y_b(p) − y_root(p)) s − y_max)]²

over the free channels of ``p`` (``s`` converts data units to the target's units; the last,
optional soft term pushes a second joint ``b``, e.g. the elbow, below a height), clipping the free
channels to the skeleton's joint limits after every step.
"""

from __future__ import annotations

from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np
import optax

from jaxlrl.motion.fk import fk
from jaxlrl.motion.skeleton import Skeleton

__all__ = ["solve_ik"]


def solve_ik(
    skeleton: Skeleton,
    start,
    free: Sequence[str],
    effector: int,
    target,
    *,
    scale: float = 1.0,
    below: tuple[int, float] | None = None,
    reg: float = 1e-4,
    steps: int = 3000,
    lr: float = 0.5,
) -> tuple[np.ndarray, float]:
    """A pose near ``start`` whose effector (relative to the root) reaches ``target``.

    Args:
      skeleton: the skeleton.
      start: ``[D]`` initial pose (channel values).
      free: names of the channels the solver may change.
      effector: joint index (into FK's J axis) of the effector.
      target: ``[3]`` effector position relative to the root joint, in units of ``scale``.
      scale: data units → target units (e.g. ``1 / 0.45`` for inches on a CMU skeleton).
      below: optional ``(joint, y_max)``: penalise that joint rising above ``y_max`` over
        the root (a soft, squared penalty traded against the effector error).
      reg: weight of ``‖p − start‖²`` on the free channels (degrees²).
      steps, lr: Adam iterations and step size.

    Returns:
      ``(pose [D], loss)``.
    """
    start = np.asarray(start, np.float64)
    idx = np.array([skeleton.channel_index(c) for c in free])
    lim = skeleton.channel_limits[idx]
    target = jnp.asarray(target, jnp.float64)

    def loss(v):
        joints = fk(skeleton, jnp.asarray(start).at[idx].set(v))
        rel = (joints - joints[0]) * scale
        val = jnp.sum((rel[effector] - target) ** 2) + reg * jnp.sum((v - start[idx]) ** 2)
        if below is not None:
            val = val + jnp.maximum(rel[below[0], 1] - below[1], 0.0) ** 2
        return val

    opt = optax.adam(lr)

    def step(carry, _):
        v, st = carry
        g = jax.grad(loss)(v)
        up, st = opt.update(g, st)
        return (jnp.clip(v + up, lim[:, 0], lim[:, 1]), st), None

    v0 = jnp.asarray(start[idx])
    (v, _), _ = jax.lax.scan(step, (v0, opt.init(v0)), None, length=steps)
    pose = start.copy()
    pose[idx] = np.asarray(v)
    return pose, float(loss(v))
