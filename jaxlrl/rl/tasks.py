"""Tasks on the grid MDP: target/obstacle boxes compiled to per-state reward arrays.

A :class:`Task` (target AABB, obstacle AABBs, in the body frame, data units) compiles with a
:class:`RewardConfig` to :class:`TaskArrays` (``reward [S]``, ``terminal [S]``, ...), so any
number of tasks stack along a leading batch axis (:func:`stack_tasks`).

Reward of entering state ``s'`` (paper Sec. 4, ``r = r_var + r_target``)::

    r_var(s')    = -variance_weight * (var(s') - min var) / (max var - min var)   (<= 0)
    r_target(s') = target_reward            if the effector is inside the target box
    r_obst(s')   = -obstacle_penalty        if the arm chain passes through an obstacle
    r(s')        = r_var(s') + r_target(s') + r_obst(s') + step_reward

so the most confident grid point scores 0 and the least confident ``-variance_weight``
(``RewardConfig.variance_scale`` picks the scale: ``"linear"`` as above, ``"log"`` the same on
``ln var``, ``"excess"`` only the excess of ``ln var`` over a reference, zero below it)::

    r_var(s') = -variance_weight * max(0, ln var(s') - ln ref) / (ln max var - ln ref)
                - confidence_penalty * [var(s') > ref]

(the paper: "low confident points will be denoted with a negative value with big
magnitude": ``confidence_penalty`` is that magnitude, paid on every state less confident than
the reference, so a path detours through confident poses whenever the detour costs less).

The obstacle test sweeps the arm: ``GridMDP.body_points [S, K, 3]`` is a chain of points
(consecutive points are segments, e.g. thorax end → shoulder → elbow → wrist → hand → fist)
with the effector appended as its last point, and a state hits an obstacle when any segment
meets the box (:func:`jaxlrl.rl.geometry.chain_hits_box`), not only when a joint lies inside.
Target states are terminal. Obstacles (``RewardConfig.obstacle_mode``):

* ``"terminate"`` (default): entering an obstacle state ends the episode with the penalty;
* ``"block"``: the move is refused — the agent stays where it is, receives the reward of
  its current state plus ``-obstacle_penalty``, and the episode goes on.

A state that is both target and obstacle counts as obstacle (never a success).
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from jaxlrl.errors import JaxlrlError
from jaxlrl.rl.geometry import chain_hits_box
from jaxlrl.rl.types import GridMDP, TaskArrays, config_from_dict

__all__ = [
    "EFFECTOR_NAMES",
    "Box",
    "RewardConfig",
    "Task",
    "TaskArrays",
    "check_start",
    "compile_task",
    "make_task_arrays",
    "stack_tasks",
    "vec3",
]

#: Effector names a :class:`Task` may use (the one definition; the task-file parser uses it).
EFFECTOR_NAMES = ("left_fist", "right_fist")
#: Variance floor of the ``"log"`` and ``"excess"`` variance scales.
VARIANCE_FLOOR = 1e-12


def vec3(value: Any, field: str, *, file: str | None = None) -> tuple[float, float, float]:
    """Three finite floats ``(x, y, z)`` from a list, tuple or ``[3]`` array of numbers.

    Args:
      value: the candidate (e.g. a box corner read from a task file).
      field: name used in errors (an element's error names ``field[i]``).
      file: the file ``value`` came from, if any (named in errors).

    Returns:
      ``(x, y, z)`` as Python floats.

    Raises:
      JaxlrlError: not a sequence of three numbers (bools and strings are not numbers), or
        a NaN/inf.
    """
    if isinstance(value, np.ndarray):
        value = value.tolist() if value.ndim == 1 else value
    if not isinstance(value, (list, tuple)) or len(value) != 3:
        raise JaxlrlError(
            f"expected a list of 3 numbers [x, y, z], got {value!r}", file=file, field=field
        )
    vals = []
    for i, v in enumerate(value):
        if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, float, np.number)):
            raise JaxlrlError(f"expected a number, got {v!r}", file=file, field=f"{field}[{i}]")
        if not math.isfinite(float(v)):
            raise JaxlrlError(
                f"expected a finite number, got {v!r}", file=file, field=f"{field}[{i}]"
            )
        vals.append(float(v))
    return tuple(vals)


@dataclasses.dataclass(frozen=True)
class Box:
    """Axis-aligned box ``lo <= p <= hi`` (body frame, data units), validated.

    Args:
      lo: ``(x, y, z)`` lower corner.
      hi: ``(x, y, z)`` upper corner; every component must be ``>= lo``.
    """

    lo: tuple[float, float, float]
    hi: tuple[float, float, float]

    def __post_init__(self):
        lo, hi = vec3(self.lo, "lo"), vec3(self.hi, "hi")
        bad = [ax for ax, a, b in zip("xyz", lo, hi) if a > b]
        if bad:
            raise JaxlrlError(
                f"box min > max along {','.join(bad)}: min {list(lo)}, max "
                f"{list(hi)}; expected min <= max",
                field="lo",
            )
        object.__setattr__(self, "lo", lo)
        object.__setattr__(self, "hi", hi)

    def contains(self, p: np.ndarray) -> np.ndarray:
        """``[...]`` bool: points ``p [..., 3]`` inside the (closed) box."""
        p = np.asarray(p)
        return np.all((p >= np.asarray(self.lo)) & (p <= np.asarray(self.hi)), axis=-1)

    def to_dict(self) -> dict:
        return {"lo": list(self.lo), "hi": list(self.hi)}


@dataclasses.dataclass(frozen=True)
class Task:
    """A reaching task: target box, obstacle boxes, effector name, optional start state.

    Args:
      name: label used in messages and outputs.
      target: the target :class:`Box` for the effector.
      obstacles: boxes no part of the arm chain (``GridMDP.body_points`` + effector) may
        pass through.
      effector: ``"left_fist"`` or ``"right_fist"``; the MDP's ``effector`` array must hold
        this effector's positions (build one MDP per effector).
      start: start grid state; ``None`` means the caller's default (the guard pose).
    """

    name: str
    target: Box
    obstacles: tuple[Box, ...] = ()
    effector: str = "left_fist"
    start: int | None = None

    def __post_init__(self):
        if not isinstance(self.name, str) or not self.name:
            raise JaxlrlError(f"expected a non-empty string, got {self.name!r}", field="name")
        if not isinstance(self.target, Box):
            raise JaxlrlError(f"expected a Box, got {type(self.target).__name__}", field="target")
        obstacles = tuple(self.obstacles)
        for i, box in enumerate(obstacles):
            if not isinstance(box, Box):
                raise JaxlrlError(
                    f"expected a Box, got {type(box).__name__}", field=f"obstacles[{i}]"
                )
        object.__setattr__(self, "obstacles", obstacles)
        if self.effector not in EFFECTOR_NAMES:
            raise JaxlrlError(
                f"expected one of {EFFECTOR_NAMES}, got {self.effector!r}", field="effector"
            )
        if self.start is not None and (
            isinstance(self.start, bool) or int(self.start) != self.start or self.start < 0
        ):
            raise JaxlrlError(
                f"expected a non-negative state index or None, got {self.start!r}", field="start"
            )

    def to_dict(self) -> dict:
        return {
            "name": self.name,
            "target": self.target.to_dict(),
            "obstacles": [b.to_dict() for b in self.obstacles],
            "effector": self.effector,
            "start": self.start,
        }


def _optional_magnitude(cfg, name: str) -> None:
    """The field as a float >= 0 (in place), ``None`` kept, or an error naming it."""
    v = getattr(cfg, name)
    if v is None:
        return
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
        raise JaxlrlError(f"expected a finite number >= 0 or None, got {v!r}", field=name)
    object.__setattr__(cfg, name, float(v))


@dataclasses.dataclass(frozen=True)
class RewardConfig:
    """Reward settings (see the module docstring for the formula).

    Args:
      variance_weight: scale of ``r_var`` (>= 0); the least confident state scores ``-w``.
      target_reward: paid on entering a target state (> 0).
      obstacle_penalty: magnitude (>= 0) paid on entering / bumping into an obstacle.
      obstacle_mode: ``"terminate"`` or ``"block"``.
      step_reward: added to every transition (<= 0 favours short paths; default 0).
      variance_scale: ``"linear"`` (the formula above) or ``"log"`` (the same normalisation
        applied to ``log var``, floored at :data:`VARIANCE_FLOOR`): GP variance spans many
        decades, and on the linear scale everything but the far corners of the grid scores
        ≈ 0, so paths cut through poorly supported regions; the log scale keeps them on
        the data; ``"excess"``: ``-w * max(0, ln var - ln variance_ref) / (ln max var -
        ln variance_ref)``, i.e. 0 on every state at most as uncertain as the reference and
        ``-w`` at the least confident one (0 everywhere when ``max var <= variance_ref``).
      variance_ref: the reference variance of ``"excess"`` (finite, > 0; needed there when a
        task is compiled, ignored by the other scales), e.g. the 95th percentile of the
        variance at the training data's latent points (what the planning pipeline sets when
        it is ``None``).
      confidence_penalty: magnitude (>= 0) paid, on the ``"excess"`` scale, on entering any
        state whose variance exceeds ``variance_ref`` (on top of the graded term; default 0).
      unconfident_route: what a planner does with a reachable target whose exact optimum
        under these rewards is never to reach it (every route crosses poses that cost more
        than the target pays): ``"reach"`` raises that task's target reward just enough that
        reaching beats not reaching (:func:`jaxlrl.rl.reach.reaching_bonus`) and reports
        the route as unconfident; ``"refuse"`` keeps the rewards (the plan does not reach,
        and says why).
      strike_cost: magnitude (>= 0) of the direct-strike cost a planner adds on entering
        each non-terminal state: ``strike_cost · min(2, d(s') / d(start))``, ``d`` the
        effector's distance to the target box (:func:`jaxlrl.rl.reach.add_strike_cost`;
        default 0: the paper's rewards).
      line_cost: magnitude (>= 0) of the straight-line cost a planner adds on entering each
        non-terminal state: ``line_cost · min(1, h(s') / d(start))``, ``h`` the effector's
        distance to the straight segment from its start position to the nearest point of
        the target box (:func:`jaxlrl.rl.reach.add_line_cost`; only on a task with a
        confident route, :func:`jaxlrl.rl.assess_task`; default 0: the paper's rewards).
      crossing_penalty: the ``confidence_penalty`` a planner uses instead on a task none of
        whose routes stays on confident states (>= 0; ``None``: ``confidence_penalty``).
        There the flat penalty no longer keeps the path on confident poses, it only counts
        them, and sends the path on long detours to cross where the unconfident band is
        narrowest; the graded term still steers it through the most confident of them
        (:func:`jaxlrl.rl.assess_task`).
    """

    variance_weight: float = 1.0
    target_reward: float = 10.0
    obstacle_penalty: float = 10.0
    obstacle_mode: str = "terminate"
    step_reward: float = 0.0
    variance_scale: str = "linear"
    variance_ref: float | None = None
    confidence_penalty: float = 0.0
    unconfident_route: str = "reach"
    strike_cost: float = 0.0
    crossing_penalty: float | None = None
    line_cost: float = 0.0

    def __post_init__(self):
        _optional_magnitude(self, "crossing_penalty")
        for name in (
            "variance_weight",
            "target_reward",
            "obstacle_penalty",
            "step_reward",
            "confidence_penalty",
            "strike_cost",
            "line_cost",
        ):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise JaxlrlError(f"expected a finite number, got {v!r}", field=name)
            object.__setattr__(self, name, float(v))
        if self.variance_weight < 0:
            raise JaxlrlError(f"expected >= 0, got {self.variance_weight}", field="variance_weight")
        for name in ("confidence_penalty", "strike_cost", "line_cost", "obstacle_penalty"):
            if getattr(self, name) < 0:
                raise JaxlrlError(
                    f"expected >= 0 (a magnitude), got {getattr(self, name)}", field=name
                )
        if self.target_reward <= 0:
            raise JaxlrlError(f"expected > 0, got {self.target_reward}", field="target_reward")
        if self.variance_scale not in ("linear", "log", "excess"):
            raise JaxlrlError(
                f"expected 'linear', 'log' or 'excess', got {self.variance_scale!r}",
                field="variance_scale",
            )
        ref = self.variance_ref
        if ref is not None:
            if (
                isinstance(ref, bool)
                or not isinstance(ref, (int, float))
                or not math.isfinite(ref)
                or ref <= 0
            ):
                raise JaxlrlError(
                    f"expected a finite number > 0 or None, got {ref!r}", field="variance_ref"
                )
            object.__setattr__(self, "variance_ref", float(ref))
        if self.unconfident_route not in ("reach", "refuse"):
            raise JaxlrlError(
                f"expected 'reach' or 'refuse', got {self.unconfident_route!r}",
                field="unconfident_route",
            )
        if self.obstacle_mode not in ("terminate", "block"):
            raise JaxlrlError(
                f"expected 'terminate' or 'block', got {self.obstacle_mode!r}",
                field="obstacle_mode",
            )

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], *, file: str | None = None) -> RewardConfig:
        """Builds the config from ``{field: value}`` (missing fields: defaults).

        Raises:
          JaxlrlError: an unknown key (named) or an invalid value.
        """
        return config_from_dict(cls, data, file=file)

    def to_dict(self) -> dict:
        """``{field: value}``; :meth:`from_dict` inverts it."""
        return dataclasses.asdict(self)


def make_task_arrays(
    reward, terminal, *, target=None, blocked=None, penalty=None, obstacle=None, name: str = "task"
) -> TaskArrays:
    """Validated :class:`TaskArrays` from raw per-state maps (toy problems, custom rewards).

    Args:
      reward: ``[S]`` finite rewards of entering each state.
      terminal: ``[S]`` bool terminal states.
      target: ``[S]`` bool success states (default: ``terminal``).
      blocked, penalty, obstacle: optional ``[S]`` maps (default none / 0).
      name: used in error messages.

    Raises:
      JaxlrlError: a NaN/inf reward, mismatched shapes, or no target state.
    """
    reward = np.asarray(reward, dtype=np.float64)
    if reward.ndim != 1:
        raise JaxlrlError(
            f"task {name!r}: expected reward of shape [S], got {reward.shape}", field="reward"
        )
    S = reward.shape[0]
    bad = np.flatnonzero(~np.isfinite(reward))
    if bad.size:
        raise JaxlrlError(
            f"task {name!r}: reward is NaN/inf at {bad.size} state(s) "
            f"(first: {int(bad[0])}); expected finite rewards",
            field="reward",
        )

    def _bool(x, default, field):
        x = np.full(S, default, bool) if x is None else np.asarray(x, dtype=bool)
        if x.shape != (S,):
            raise JaxlrlError(f"task {name!r}: expected shape [S={S}], got {x.shape}", field=field)
        return x

    terminal = _bool(terminal, False, "terminal")
    target = terminal.copy() if target is None else _bool(target, False, "target")
    blocked = _bool(blocked, False, "blocked")
    obstacle = _bool(obstacle, False, "obstacle")
    penalty = np.zeros(S) if penalty is None else np.asarray(penalty, dtype=np.float64)
    if penalty.shape != (S,) or not np.all(np.isfinite(penalty)):
        raise JaxlrlError(
            f"task {name!r}: expected finite penalty of shape [S={S}]", field="penalty"
        )
    if not target.any():
        raise JaxlrlError(f"task {name!r}: no target state", field="target")
    return TaskArrays(
        reward=reward,
        terminal=terminal,
        blocked=blocked,
        penalty=penalty,
        target=target,
        obstacle=obstacle,
    )


def compile_task(mdp: GridMDP, task: Task, reward_cfg: RewardConfig | None = None) -> TaskArrays:
    """Compiles a :class:`Task` on ``mdp`` into :class:`TaskArrays`.

    Args:
      mdp: the grid MDP (its ``effector`` must be the task's effector).
      task: target / obstacles.
      reward_cfg: reward settings (default :class:`RewardConfig()`).

    Returns:
      The task's per-state arrays (numpy, float64 / bool).

    Raises:
      JaxlrlError: no grid state puts the effector inside the target (the message names the
        task and the effector's reachable extent), or every target state is inside an
        obstacle, or the variance produces non-finite rewards.

    References:
      Reinforcement Learning in Latent Space, Sec. 4 (reward = variance term + target term).
    """
    cfg = reward_cfg or RewardConfig()
    if not isinstance(task, Task):
        raise JaxlrlError(f"expected a Task, got {type(task).__name__}", field="task")
    eff = np.asarray(mdp.effector, dtype=np.float64)
    body = np.asarray(mdp.body_points, dtype=np.float64)
    var = np.asarray(mdp.variance, dtype=np.float64)
    in_target = task.target.contains(eff)
    if not in_target.any():
        lo, hi = eff.min(axis=0), eff.max(axis=0)
        raise JaxlrlError(
            f"task {task.name!r}: no grid state puts the {task.effector} inside the target box "
            f"{list(task.target.lo)}–{list(task.target.hi)}; the {task.effector} reaches "
            f"x [{lo[0]:.3g}, {hi[0]:.3g}], y [{lo[1]:.3g}, {hi[1]:.3g}], "
            f"z [{lo[2]:.3g}, {hi[2]:.3g}]",
            field="target",
        )
    chain = np.concatenate([body, eff[:, None]], axis=1)  # [S, K + 1, 3]: arm, then effector
    obstacle = np.zeros(var.shape[0], bool)
    for box in task.obstacles:
        obstacle |= chain_hits_box(chain, box.lo, box.hi)
    target = in_target & ~obstacle
    if not target.any():
        raise JaxlrlError(
            f"task {task.name!r}: every grid state inside the target box also "
            "touches an obstacle; no state can succeed",
            field="obstacles",
        )
    r_var = _variance_reward(var, cfg)
    reward = r_var + cfg.step_reward + cfg.target_reward * target
    if cfg.obstacle_mode == "terminate":
        reward = reward - cfg.obstacle_penalty * obstacle
        terminal = target | obstacle
        blocked = np.zeros_like(obstacle)
        penalty = np.zeros_like(var)
    else:
        terminal = target.copy()
        blocked = obstacle.copy()
        penalty = -cfg.obstacle_penalty * obstacle
    return make_task_arrays(
        reward,
        terminal,
        target=target,
        blocked=blocked,
        penalty=penalty,
        obstacle=obstacle,
        name=task.name,
    )


def _variance_reward(var: np.ndarray, cfg: RewardConfig) -> np.ndarray:
    """``r_var [S]`` (<= 0) of the variance ``var [S]`` on ``cfg.variance_scale``."""
    if cfg.variance_scale == "excess":  # zero up to the reference, -w at the least confident
        if cfg.variance_ref is None:
            raise JaxlrlError(
                "variance_scale 'excess' needs variance_ref (a finite variance > 0; the planning "
                "pipeline sets it from the training data)",
                field="variance_ref",
            )
        lv = np.log(np.maximum(var, VARIANCE_FLOOR))
        ref = math.log(max(cfg.variance_ref, VARIANCE_FLOOR))
        span = float(lv.max() - ref)
        if span <= 0:
            return np.zeros_like(var)
        graded = -cfg.variance_weight * np.maximum(lv - ref, 0.0) / span
        return graded - cfg.confidence_penalty * (lv > ref)
    if cfg.variance_scale == "log":  # confidence measured in decades of GP variance
        var = np.log(np.maximum(var, VARIANCE_FLOOR))
    span = float(var.max() - var.min())
    return -cfg.variance_weight * ((var - var.min()) / span if span > 0 else np.zeros_like(var))


def stack_tasks(tasks: Sequence[TaskArrays]) -> TaskArrays:
    """Stacks tasks along a new leading axis: every field becomes ``[T, S]``."""
    tasks = list(tasks)
    if not tasks:
        raise JaxlrlError("expected at least one task", field="tasks")
    shapes = {np.shape(t.reward) for t in tasks}
    if len(shapes) != 1:
        raise JaxlrlError(f"tasks have different state counts: {sorted(shapes)}", field="tasks")
    return TaskArrays(*(np.stack([np.asarray(f) for f in fields]) for fields in zip(*tasks)))


def check_start(mdp: GridMDP, task: TaskArrays, start: int, *, name: str = "task") -> None:
    """Checks that ``start`` is a valid state from which some target state is reachable.

    Breadth-first search over the deterministic transitions: terminal states are entered
    but not left, blocked states are never entered.

    Raises:
      JaxlrlError: start out of range, terminal or blocked, or no target reachable.
    """
    nxt = np.asarray(mdp.next_state)
    S = nxt.shape[0]
    if isinstance(start, bool) or int(start) != start or not 0 <= int(start) < S:
        raise JaxlrlError(
            f"task {name!r}: start state must be an int in [0, {S}), got {start!r}", field="start"
        )
    start = int(start)
    terminal, blocked = np.asarray(task.terminal), np.asarray(task.blocked)
    target = np.asarray(task.target)
    if terminal[start] or blocked[start]:
        raise JaxlrlError(
            f"task {name!r}: start state {start} is terminal or inside an "
            "obstacle; expected a free state",
            field="start",
        )
    seen = np.zeros(S, bool)
    seen[start] = True
    queue = deque([start])
    while queue:
        s = queue.popleft()
        for s2 in nxt[s]:
            if seen[s2] or blocked[s2]:
                continue
            seen[s2] = True
            if target[s2]:
                return
            if not terminal[s2]:
                queue.append(int(s2))
    raise JaxlrlError(
        f"task {name!r}: no target state is reachable from start state {start} "
        f"without passing an obstacle ({int(seen.sum())} states reachable)",
        field="target",
    )
