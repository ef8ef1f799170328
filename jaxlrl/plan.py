"""The cGPLVM-RL pipeline (the paper's Figure 4): data → latent model → grid → tasks →
batched learners → best trace per task → poses Y* → FK.

One config (:class:`PlanConfig`, saved as JSON with every run) and three calls:

* :func:`load_dataset` — the embedded generator or CMU ASF/AMC takes (segmented into punches);
* :func:`fit_latent` — a GPDM / GPLVM / back-constrained GPLVM / PCA latent model;
* :func:`plan` — grid, tasks, one batched jit of learners, best trace per task, poses, FK and
  the summary numbers (success rate, episodes to converge, path length, novelty of the
  terminal pose).

:func:`run` chains them; :func:`write_run` puts a run on disk (checkpoints, figures, GIFs,
AMC/BVH exports, ``summary.json``). Everything returned is arrays (numpy) so notebooks and
experiment scripts can use the results directly.
"""
from __future__ import annotations

import dataclasses
import json
import math
import os
import time
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from jaxlrl.errors import JaxlrlError
from jaxlrl.taskfile import BoxSpec, TaskFile, TaskSpec, parse_task_dict

__all__ = [
    "PlanConfig",
    "PlanResult",
    "TaskOutcome",
    "PAPER_TASKS",
    "paper_task_file",
    "load_dataset",
    "fit_latent",
    "build_grid",
    "plan",
    "run",
    "write_run",
]

#: The paper's four Experiment-2 tasks (body frame, the paper's ASF units; Figure 7 a–d).
PAPER_TASKS: tuple[dict, ...] = (
    {"name": "a", "target": {"min": [-2, 12, 18], "max": [2, 15, 23]},
     "obstacles": [{"min": [-2, 12, 18], "max": [0, 15, 23]}]},
    {"name": "b", "target": {"min": [-2, 12, 18], "max": [0, 15, 23]}},
    {"name": "c", "target": {"min": [-2, 15, 18], "max": [2, 16, 23]}},
    {"name": "d", "target": {"min": [-2, 18, 18], "max": [0, 20, 23]}},
)


@dataclasses.dataclass(frozen=True)
class PlanConfig:
    """Everything a run depends on (saved as ``config.json``).

    Attributes:
      data: ``"synthetic"`` (embedded generator) or ``"cmu"`` (``asf`` + ``amc`` files).
      asf, amc: CMU skeleton and takes (``data="cmu"``).
      data_seed: generator seed.
      model: latent model kind (``gpdm`` | ``gplvm`` | ``bc-gplvm`` | ``pca``).
      latent_dim: Q (the grid needs 2).
      fit_iters: optimiser iterations (``None``: the fitter's default).
      fit_seed: fit seed (restarts, initial noise).
      grid_shape: (nx, ny) grid over the latent bounding box.
      grid_margin: fraction of the bounding box added on each side.
      seeds: learners per task.
      learner: overrides of :class:`jaxlrl.rl.LearnerConfig` fields.
      reward: overrides of :class:`jaxlrl.rl.RewardConfig` fields.
    """

    data: str = "synthetic"
    asf: str | None = None
    amc: tuple[str, ...] = ()
    data_seed: int = 0
    model: str = "gpdm"
    latent_dim: int = 2
    fit_iters: int | None = None
    fit_seed: int = 0
    grid_shape: tuple[int, int] = (50, 40)
    grid_margin: float = 0.1
    seeds: int = 32
    learner: dict = dataclasses.field(default_factory=dict)
    reward: dict = dataclasses.field(default_factory=dict)

    def __post_init__(self):
        if self.data not in ("synthetic", "cmu"):
            raise JaxlrlError(f"expected 'synthetic' or 'cmu', got {self.data!r}", field="data")
        if self.data == "cmu" and (not self.asf or not self.amc):
            raise JaxlrlError("data='cmu' needs an ASF file and at least one AMC file",
                              field="asf/amc")
        if self.model not in ("gpdm", "gplvm", "bc-gplvm", "pca"):
            raise JaxlrlError(f"expected gpdm, gplvm, bc-gplvm or pca, got {self.model!r}",
                              field="model")
        if self.latent_dim != 2:
            raise JaxlrlError(f"the planning grid is 2-D: latent_dim must be 2, got "
                              f"{self.latent_dim}", field="latent_dim")
        if (len(self.grid_shape) != 2 or any(int(n) < 2 for n in self.grid_shape)):
            raise JaxlrlError(f"expected two grid sizes >= 2, got {self.grid_shape!r}",
                              field="grid_shape")
        if not (isinstance(self.seeds, int) and self.seeds >= 1):
            raise JaxlrlError(f"expected a positive integer, got {self.seeds!r}", field="seeds")
        if not (math.isfinite(self.grid_margin) and self.grid_margin >= 0):
            raise JaxlrlError(f"expected a margin >= 0, got {self.grid_margin!r}",
                              field="grid_margin")
        object.__setattr__(self, "amc", tuple(str(a) for a in self.amc))
        object.__setattr__(self, "grid_shape", tuple(int(n) for n in self.grid_shape))

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["amc"] = list(self.amc)
        d["grid_shape"] = list(self.grid_shape)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "PlanConfig":
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = set(d) - names
        if unknown:
            raise JaxlrlError(f"unknown config key(s) {sorted(unknown)}", field="config")
        d = dict(d)
        if "amc" in d:
            d["amc"] = tuple(d["amc"])
        if "grid_shape" in d:
            d["grid_shape"] = tuple(d["grid_shape"])
        return cls(**d)


def paper_task_file(offset: Sequence[float] = (0.0, 0.0, 0.0), seeds: int | None = None
                    ) -> TaskFile:
    """The paper's four tasks, shifted by a stated body-frame ``offset`` (data units)."""
    return parse_task_dict({"task": [dict(t) for t in PAPER_TASKS], "offset": list(offset),
                            **({"seeds": seeds} if seeds else {})}, file="<paper tasks>")


# --------------------------------------------------------------------------------------
# data and model


def load_dataset(cfg: PlanConfig):
    """The dataset the config names (embedded generator or segmented CMU takes)."""
    from jaxlrl import motion

    if cfg.data == "synthetic":
        return motion.make_punching_dataset(seed=cfg.data_seed)
    return motion.load_cmu_punches(cfg.asf, list(cfg.amc))


def _fit_config(cfg: PlanConfig):
    from jaxlrl import latent

    kwargs = {"model": cfg.model, "latent_dim": cfg.latent_dim, "seed": cfg.fit_seed}
    if cfg.fit_iters is not None:
        kwargs["iters"] = cfg.fit_iters
    return latent.FitConfig(**kwargs)


def fit_latent(dataset, cfg: PlanConfig, *, progress: bool = False):
    """Fits the configured latent model on ``dataset``; returns ``(model, info)``."""
    from jaxlrl import latent

    return latent.fit(dataset.Y, dataset.seq_starts, _fit_config(cfg), progress=progress)


def build_grid(model, dataset, cfg: PlanConfig):
    """The latent grid (mean pose, variance, FK joints, fist) the learners plan on."""
    from jaxlrl import latent

    return latent.make_grid(model, dataset.skeleton, shape=cfg.grid_shape,
                            margin=cfg.grid_margin)


# --------------------------------------------------------------------------------------
# planning


@dataclasses.dataclass(frozen=True)
class TaskOutcome:
    """What one task produced (the best learner over seeds, plus batch statistics).

    Attributes:
      name: task name.
      best: batch index of the best learner (highest-return greedy path among successes).
      path: grid states of the best greedy path [T].
      latent_path: latent points of that path [T, Q].
      poses: synthesised poses along the path [T, D] (data units).
      joints: FK joint positions along the path [T, J, 3].
      success_rate: fraction of seeds whose greedy path reaches the target.
      episodes_to_converge: median over successful seeds of the episode after which the
        greedy path stopped changing (``None`` if no seed succeeded).
      path_length: moves in the best path (``None`` if no seed succeeded).
      terminal_novelty: distance from the terminal pose to the nearest training frame
        divided by the median consecutive-frame distance (standardised space).
      terminal_is_new: ``terminal_novelty > 1`` — the terminal pose is farther from every
        training frame than a typical frame step, i.e. synthesised, not replayed.
    """

    name: str
    best: int
    path: np.ndarray
    latent_path: np.ndarray
    poses: np.ndarray
    joints: np.ndarray
    success: bool
    success_rate: float
    episodes_to_converge: float | None
    path_length: int | None
    terminal_novelty: float
    terminal_is_new: bool

    def summary(self) -> dict:
        return {
            "name": self.name,
            "success_rate": float(self.success_rate),
            "episodes_to_converge": self.episodes_to_converge,
            "path_length": self.path_length,
            "terminal_is_new": bool(self.terminal_is_new),
            "terminal_novelty": float(self.terminal_novelty),
            "best_learner": int(self.best),
        }


@dataclasses.dataclass(frozen=True, eq=False)
class PlanResult:
    """Everything :func:`plan` computed (numpy arrays).

    Attributes:
      tasks: the task specs (boxes already shifted by the file's offset).
      task_file: the parsed task file.
      start_states: grid start state per task [T].
      batch: the learners' :class:`jaxlrl.rl.BatchResult` (B = T × seeds).
      outcomes: one :class:`TaskOutcome` per task.
      learner_config, reward_config: what the learners ran with.
      wall_s: seconds spent in :func:`plan`.
    """

    tasks: tuple[TaskSpec, ...]
    task_file: TaskFile
    start_states: np.ndarray
    batch: Any
    outcomes: tuple[TaskOutcome, ...]
    learner_config: Any
    reward_config: Any
    mdp: Any
    wall_s: float

    def summary(self) -> dict:
        rows = [o.summary() for o in self.outcomes]
        out = {"tasks": rows, "plan_wall_s": self.wall_s, "offset": list(self.task_file.offset)}
        by_name = {o.name: o for o in self.outcomes}
        if "a" in by_name and "b" in by_name:
            a, b = by_name["a"], by_name["b"]
            out["a_differs_from_b"] = bool(
                a.path.shape != b.path.shape or not np.array_equal(a.path, b.path))
        return out


def _nearest_state(grid, x) -> int:
    points = np.asarray(grid.points)
    return int(np.argmin(np.sum((points - np.asarray(x)[None, : points.shape[1]]) ** 2, -1)))


def resolve_start(start, model, dataset, grid) -> int:
    """Grid state for a task's ``start`` ("guard", a state index or a latent point)."""
    n_states = int(np.asarray(grid.points).shape[0])
    if isinstance(start, str):  # "guard": the latent point of the dataset's guard frame
        return _nearest_state(grid, np.asarray(model.X)[dataset.guard_frame])
    if isinstance(start, int):
        if start >= n_states:
            raise JaxlrlError(f"start state {start} is outside the grid (S = {n_states})",
                              field="start")
        return start
    return _nearest_state(grid, np.asarray(start, float))


def _frame_spacing(Z: np.ndarray, seq_starts: np.ndarray) -> float:
    ends = np.r_[seq_starts[1:], len(Z)]
    steps = [np.linalg.norm(np.diff(Z[s:e], axis=0), axis=-1) for s, e in zip(seq_starts, ends)
             if e - s > 1]
    steps = np.concatenate(steps) if steps else np.zeros(1)
    return float(np.median(steps[steps > 0])) if np.any(steps > 0) else 1.0


def terminal_novelty(pose: np.ndarray, dataset) -> float:
    """Nearest-training-frame distance of ``pose`` [D] over the median frame step."""
    Z = dataset.standardise(dataset.Y)
    z = dataset.standardise(np.asarray(pose)[None])[0]
    d_min = float(np.min(np.linalg.norm(Z - z[None], axis=-1)))
    return d_min / _frame_spacing(Z, np.asarray(dataset.seq_starts))


def plan(model, dataset, grid, task_file: TaskFile, cfg: PlanConfig, *,
         progress: bool = False, checkpoint_dir: str | os.PathLike | None = None,
         resume: bool = False) -> PlanResult:
    """Runs every task × seed learner in one batched call and extracts the best traces.

    Args:
      model: fitted latent model (its ``X`` locates the guard start state).
      dataset: the training data (novelty of terminal poses is measured against it).
      grid: :class:`jaxlrl.latent.LatentGrid` from :func:`build_grid`.
      task_file: tasks (boxes in the body frame, already offset).
      cfg: run config (seeds, learner and reward overrides; the task file's learner/reward
        tables override the config's).
      progress: tqdm bars over episode chunks.
      checkpoint_dir: save Q-tables/curves after each episode chunk (orbax); with
        ``resume`` continue from the last complete chunk.

    Returns:
      A :class:`PlanResult`.
    """
    from jaxlrl import motion, rl

    t0 = time.perf_counter()
    skeleton = dataset.skeleton
    seeds = int(task_file.seeds or cfg.seeds)
    try:
        learner_cfg = rl.LearnerConfig(**{**cfg.learner, **task_file.learner})
        reward_cfg = rl.RewardConfig(**{**cfg.reward, **task_file.reward})
    except TypeError as err:
        raise JaxlrlError(f"unknown learner/reward setting: {err}", file=task_file.source,
                          field="learner/reward") from None
    effectors = {t.effector for t in task_file.tasks}
    if len(effectors) != 1:
        raise JaxlrlError("all tasks of one plan must use the same effector, got "
                          f"{sorted(effectors)}", file=task_file.source, field="effector")
    effector = effectors.pop()
    side = "left" if effector == "left_fist" else "right"
    eff_j = motion.effector_index(skeleton, effector)
    joints = np.asarray(grid.joints)
    arm = list(motion.arm_indices(skeleton, side))
    mdp = rl.make_grid_mdp(tuple(len(a) for a in grid.axes), np.asarray(grid.variance),
                           joints[:, eff_j], joints[:, arm])
    compiled, starts = [], []
    for spec in task_file.tasks:
        task = rl.Task(name=spec.name, target=rl.Box(spec.target.lo, spec.target.hi),
                       obstacles=tuple(rl.Box(b.lo, b.hi) for b in spec.obstacles),
                       effector=spec.effector)
        try:
            compiled.append(rl.compile_task(mdp, task, reward_cfg))
        except JaxlrlError as err:
            raise JaxlrlError(str(err), file=task_file.source, field=f"task {spec.name}") from None
        starts.append(resolve_start(spec.start, model, dataset, grid))
    tasks_arr = rl.stack_tasks(compiled)
    starts = np.asarray(starts, np.int32)
    batch = rl.run_batch(mdp, tasks_arr, starts, np.arange(seeds), learner_cfg,
                         progress=progress, checkpoint_dir=checkpoint_dir, resume=resume)
    batch = type(batch)(*[np.asarray(x) for x in batch])
    outcomes = []
    mean_pose = np.asarray(grid.mean_pose)
    points = np.asarray(grid.points)
    for t, spec in enumerate(task_file.tasks):
        idx = np.arange(t * seeds, (t + 1) * seeds)
        success = batch.success[idx].astype(bool)
        # best learner: highest greedy-path return among successes (else highest return)
        path_ret = np.array([_path_return(batch.path[b], batch.path_len[b], compiled[t],
                                          learner_cfg.gamma) for b in idx])
        score = np.where(success, path_ret, -np.inf)
        best = int(idx[np.argmax(score)]) if success.any() else int(idx[np.argmax(path_ret)])
        n = int(batch.path_len[best])
        path = batch.path[best][: n + 1]
        path = path[path >= 0]
        poses = mean_pose[path]
        js = np.asarray(motion.fk(skeleton, poses))
        conv = batch.converged_episode[idx][success]
        outcomes.append(TaskOutcome(
            name=spec.name, best=best, path=path, latent_path=points[path], poses=poses,
            joints=js, success=bool(success[best - idx[0]]),
            success_rate=float(success.mean()),
            episodes_to_converge=float(np.median(conv)) if conv.size else None,
            path_length=int(len(path) - 1) if success.any() else None,
            terminal_novelty=terminal_novelty(poses[-1], dataset),
            terminal_is_new=terminal_novelty(poses[-1], dataset) > 1.0,
        ))
    return PlanResult(tasks=task_file.tasks, task_file=task_file, start_states=starts,
                      batch=batch, outcomes=tuple(outcomes), learner_config=learner_cfg,
                      reward_config=reward_cfg, mdp=mdp, wall_s=time.perf_counter() - t0)


def _path_return(path, length, task_arrays, gamma) -> float:
    """Discounted return of a greedy path (reward of each entered state)."""
    reward = np.asarray(task_arrays.reward)
    states = np.asarray(path)[1: int(length) + 1]
    states = states[states >= 0]
    return float(np.sum(reward[states] * gamma ** np.arange(len(states))))


def run(cfg: PlanConfig, task_file: TaskFile, *, progress: bool = False):
    """data → model → grid → plan; returns ``(dataset, model, fit_info, grid, result)``."""
    dataset = load_dataset(cfg)
    model, info = fit_latent(dataset, cfg, progress=progress)
    grid = build_grid(model, dataset, cfg)
    result = plan(model, dataset, grid, task_file, cfg, progress=progress)
    return dataset, model, info, grid, result
