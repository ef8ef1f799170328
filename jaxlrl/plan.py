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

import contextlib
import dataclasses
import json
import math
import os
import time
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from jaxlrl import checkpoint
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
    "dataset_from_model",
    "model_dir",
    "load_run",
    "prepare_tasks",
    "demo_task_file",
    "fit_or_resume",
]

#: The paper's four Experiment-2 tasks (body frame, the paper's ASF units; Figure 7 a–d).
PAPER_TASKS: tuple[dict, ...] = (
    {"name": "a", "target": {"min": [-2, 12, 18], "max": [2, 15, 23]},
     "obstacles": [{"min": [-2, 12, 18], "max": [0, 15, 23]}]},
    {"name": "b", "target": {"min": [-2, 12, 18], "max": [0, 15, 23]}},
    {"name": "c", "target": {"min": [-2, 15, 18], "max": [2, 16, 23]}},
    {"name": "d", "target": {"min": [-2, 18, 18], "max": [0, 20, 23]}},
)


#: Learner settings the planner uses unless a config or task file overrides them
#: (see the note on λ in ``jaxlrl.rl.learners``; the paper's Figure 1 algorithm).
#: The sparse (ring-buffer) trace is exact to the trace tolerance (tested against dense)
#: and several times faster on CPU.
PLAN_LEARNER_DEFAULTS: dict = {"impl": "sparse"}
#: Reward settings the planner uses unless overridden (the paper's linear variance term;
#: ``{"variance_scale": "log"}`` in a task file's ``[reward]`` keeps paths closer to the
#: data, but with the default weights it solved fewer seeds of task (d) in our runs).
PLAN_REWARD_DEFAULTS: dict = {}


@dataclasses.dataclass(frozen=True)
class PlanConfig:
    """Everything a run depends on (saved as ``config.json``).

    Attributes:
      data: ``"synthetic"`` (embedded generator) or ``"cmu"`` (``asf`` + ``amc`` files).
      asf, amc: CMU skeleton and takes (``data="cmu"``).
      data_seed: generator seed.
      data_variations: generator sequences per pattern.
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
    data_variations: int = 10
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


#: Body-frame shift (data units) applied to the paper's boxes for the embedded skeleton.
#: The paper's boxes lie at z = 18..23 (forward) and y = 12..20 (up); our CMU-style skeleton
#: stands with its root at y ≈ 16.7 and its left fist reaches z ≈ 12 at most (arm ≈ 11.7
#: units), so the paper's boxes are out of reach. The shift keeps the boxes' sizes and their
#: relative layout (a/b overlap, c above, d highest) and moves them into the reachable area.
DEMO_OFFSET: tuple[float, float, float] = (2.0, 8.0, -10.0)
DEMO_OFFSET_NOTE = ("the paper's boxes (z 18-23 forward, y 12-20 up) are out of reach of the "
                    "embedded skeleton (root y 16.7, fist z <= 12.3), so every box is shifted by "
                    "a stated offset; sizes and relative layout are the paper's")


#: Why CMU boxes are shifted: ``experiments/exp2_punching.py --data cmu`` picks the shift on
#: the fitted GPDM grid (``choose_offset``) and writes it into its results.
CMU_OFFSET_NOTE = ("the paper's boxes lie below CMU subject 13's fist range (y >= 15.5) and at "
                   "the edge of its forward reach, so every box is shifted by a stated offset")


def demo_task_file(seeds: int | None = 32) -> TaskFile:
    """The paper's four tasks shifted by :data:`DEMO_OFFSET` (what ``jaxlrl demo`` plans)."""
    return paper_task_file(DEMO_OFFSET, seeds=seeds)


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
        return motion.make_punching_dataset(seed=cfg.data_seed, n_variations=cfg.data_variations)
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

    fit_cfg = _fit_config(cfg)
    with latent.tqdm_progress(fit_cfg) if progress else contextlib.nullcontext() as bar:
        return latent.fit(dataset.Y, dataset.seq_starts, fit_cfg, on_chunk=bar)


def _info_dict(info) -> dict:
    return {"objective": float(info.objective), "n_iters": int(info.n_iters),
            "converged": bool(info.converged), "message": str(info.message)}


def fit_or_resume(out: str | os.PathLike, dataset, cfg: PlanConfig, *, progress: bool = False,
                  resume: bool = False):
    """Fits into ``out/model`` (fit state in ``out/fit_state``), or loads a finished fit.

    Returns:
      ``(model, info: dict, seconds)``.
    """
    from jaxlrl import latent

    out = Path(out)
    t0 = time.perf_counter()
    if resume and checkpoint.latest_step(out / "model") is not None:
        model, meta = latent.load_model(out / "model")
        return model, dict(meta.get("extra", {}).get("fit", {})), 0.0
    fit_cfg = _fit_config(cfg)
    state_dir = out / "fit_state"
    initial = (latent.restore_fit_state(state_dir, fit_cfg, dataset.Y, dataset.seq_starts)
               if resume else None)
    save = latent.fit_checkpointer(state_dir, fit_cfg)
    with latent.tqdm_progress(fit_cfg) if progress else contextlib.nullcontext() as bar:
        model, info = latent.fit(dataset.Y, dataset.seq_starts, fit_cfg, initial=initial,
                                 on_chunk=latent.chain(bar, save))
    info = _info_dict(info)
    latent.save_model(out / "model", model, config=fit_cfg, dataset_meta=dataset.meta_dict(),
                      extra={"fit": info})
    return model, info, time.perf_counter() - t0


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
      terminal_novelty: RMS joint distance from the terminal pose to the nearest training
        frame over the median consecutive-frame joint step (see :func:`terminal_novelty`).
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
      mdp: the :class:`jaxlrl.rl.GridMDP` built from the grid.
      compiled: the per-task :class:`jaxlrl.rl.TaskArrays`.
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
    compiled: tuple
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


def _rl_task(spec: TaskSpec):
    from jaxlrl import rl

    return rl.Task(name=spec.name, target=rl.Box(spec.target.lo, spec.target.hi),
                   obstacles=tuple(rl.Box(b.lo, b.hi) for b in spec.obstacles),
                   effector=spec.effector)


def _nearest_state(grid, x) -> int:
    points = np.asarray(grid.points)
    return int(np.argmin(np.sum((points - np.asarray(x)[None, : points.shape[1]]) ** 2, -1)))


def resolve_start(start, model, dataset, grid) -> int:
    """Grid state for a task's ``start`` ("guard", a state index or a latent point)."""
    n_states = int(np.asarray(grid.points).shape[0])
    if isinstance(start, str):  # "guard": the latent point of the dataset's guard frame
        return _nearest_state(grid, np.asarray(model.x)[dataset.guard_frame])
    if isinstance(start, int):
        if start >= n_states:
            raise JaxlrlError(f"start state {start} is outside the grid (S = {n_states})",
                              field="start")
        return start
    return _nearest_state(grid, np.asarray(start, float))


def _joint_step(J: np.ndarray, seq_starts: np.ndarray) -> float:
    """Median RMS joint displacement between consecutive frames ``J [N, J, 3]``."""
    ends = np.r_[seq_starts[1:], len(J)]
    steps = [np.sqrt(np.mean(np.sum(np.diff(J[s:e], axis=0) ** 2, -1), -1))
             for s, e in zip(seq_starts, ends) if e - s > 1]
    steps = np.concatenate(steps) if steps else np.zeros(1)
    return float(np.median(steps[steps > 0])) if np.any(steps > 0) else 1.0


def terminal_novelty(pose: np.ndarray, dataset, data_joints: np.ndarray | None = None) -> float:
    """How new a pose is: RMS joint distance (FK, body frame) to the nearest training frame
    divided by the median RMS joint step between consecutive training frames.

    A value above 1 means the pose is farther from every training frame than the data moves
    in one frame: it was synthesised by the latent model, not replayed.
    """
    from jaxlrl import motion

    if data_joints is None:
        data_joints = motion.fk_numpy(dataset.skeleton, dataset.Y)
    j = motion.fk_numpy(dataset.skeleton, np.asarray(pose)[None])[0]
    return _novelty(j, data_joints, _joint_step(data_joints, np.asarray(dataset.seq_starts)))


def _novelty(joints, data_joints, step) -> float:
    """Nearest-frame RMS joint distance of ``joints [J, 3]`` over ``step``."""
    d = np.sqrt(np.mean(np.sum((data_joints - joints[None]) ** 2, -1), -1))
    return float(d.min()) / step


@dataclasses.dataclass(frozen=True, eq=False)
class PreparedTasks:
    """Tasks compiled onto a grid: what the learners need (and what rendering re-derives)."""

    mdp: Any
    compiled: tuple
    starts: np.ndarray
    seeds: int
    learner_config: Any
    reward_config: Any


def prepare_tasks(model, dataset, grid, task_file: TaskFile, cfg: PlanConfig) -> PreparedTasks:
    """Grid MDP, per-task reward arrays and start states (validated, before any jit)."""
    from jaxlrl import motion, rl

    skeleton = dataset.skeleton
    seeds = int(task_file.seeds or cfg.seeds)
    try:
        learner_cfg = rl.LearnerConfig(**{**PLAN_LEARNER_DEFAULTS, **cfg.learner,
                                          **task_file.learner})
        reward_cfg = rl.RewardConfig(**{**PLAN_REWARD_DEFAULTS, **cfg.reward,
                                        **task_file.reward})
    except TypeError as err:
        raise JaxlrlError(f"unknown learner/reward setting: {err}", file=task_file.source,
                          field="learner/reward") from None
    effectors = {t.effector for t in task_file.tasks}
    if len(effectors) != 1:
        raise JaxlrlError("all tasks of one plan must use the same effector, got "
                          f"{sorted(effectors)}", file=task_file.source, field="effector")
    effector = effectors.pop()
    side = "left" if effector == "left_fist" else "right"
    joints = np.asarray(grid.joints)
    arm = list(motion.arm_indices(skeleton, side))
    mdp = rl.make_grid_mdp(tuple(len(a) for a in grid.axes), np.asarray(grid.variance),
                           joints[:, motion.effector_index(skeleton, effector)], joints[:, arm],
                           points=np.asarray(grid.points))
    compiled, starts = [], []
    for spec in task_file.tasks:
        try:
            compiled.append(rl.compile_task(mdp, _rl_task(spec), reward_cfg))
        except JaxlrlError as err:
            raise JaxlrlError(err.message, file=task_file.source,
                              field=f"task {spec.name}") from None
        starts.append(resolve_start(spec.start, model, dataset, grid))
    return PreparedTasks(mdp=mdp, compiled=tuple(compiled), starts=np.asarray(starts, np.int32),
                         seeds=seeds, learner_config=learner_cfg, reward_config=reward_cfg)


def outcomes_from_batch(batch, prep: PreparedTasks, task_file: TaskFile, dataset, grid
                        ) -> tuple[TaskOutcome, ...]:
    """Best learner per task (highest-return successful greedy path) and its poses/FK."""
    from jaxlrl import motion

    seeds, gamma = prep.seeds, prep.learner_config.gamma
    mean_pose = np.asarray(grid.mean_pose)
    points = np.asarray(grid.points)
    outcomes = []
    grid_joints = np.asarray(grid.joints)  # FK of every grid pose, already computed
    data_joints = motion.fk_numpy(dataset.skeleton, dataset.Y)
    step = _joint_step(data_joints, np.asarray(dataset.seq_starts))
    for t, spec in enumerate(task_file.tasks):
        idx = np.arange(t * seeds, (t + 1) * seeds)
        success = np.asarray(batch.success)[idx].astype(bool)
        path_ret = np.array([_path_return(batch.path[b], batch.path_len[b], prep.compiled[t],
                                          gamma) for b in idx])
        score = np.where(success, path_ret, -np.inf) if success.any() else path_ret
        best = int(idx[np.argmax(score)])
        path = np.asarray(batch.path[best])[: int(batch.path_len[best])]
        path = path[path >= 0]
        poses = mean_pose[path]
        conv = np.asarray(batch.converged_episode)[idx][success]
        joints = grid_joints[path]
        novelty = _novelty(joints[-1], data_joints, step)
        outcomes.append(TaskOutcome(
            name=spec.name, best=best, path=path, latent_path=points[path], poses=poses,
            joints=joints,
            success=bool(success[best - idx[0]]), success_rate=float(success.mean()),
            episodes_to_converge=float(np.median(conv)) if conv.size else None,
            path_length=int(len(path) - 1) if success.any() else None,
            terminal_novelty=novelty, terminal_is_new=bool(novelty > 1.0),
        ))
    return tuple(outcomes)


def plan(model, dataset, grid, task_file: TaskFile, cfg: PlanConfig, *,
         progress: bool = False, checkpoint_dir: str | os.PathLike | None = None,
         resume: bool = False) -> PlanResult:
    """Runs every task × seed learner in one batched call and extracts the best traces.

    Args:
      model: fitted latent model (its latents locate the guard start state).
      dataset: the training data (novelty of terminal poses is measured against it).
      grid: :class:`jaxlrl.latent.LatentGrid` from :func:`build_grid`.
      task_file: tasks (boxes in the body frame, already offset).
      cfg: run config (seeds, learner and reward overrides; the task file's learner/reward
        tables override the config's).
      progress: tqdm bar over episodes.
      checkpoint_dir: save Q-tables/curves about every sixth of the run (orbax); with
        ``resume`` continue from the last complete chunk (same final Q-tables).

    Returns:
      A :class:`PlanResult`.
    """
    from jaxlrl import rl

    t0 = time.perf_counter()
    prep = prepare_tasks(model, dataset, grid, task_file, cfg)
    lc = prep.learner_config
    chunk = None
    if checkpoint_dir is not None:
        chunk = max(lc.eval_every, (lc.episodes // 6) // lc.eval_every * lc.eval_every)
    batch = rl.run_batch(prep.mdp, rl.stack_tasks(prep.compiled), prep.starts,
                         np.arange(prep.seeds), lc, progress=progress,
                         checkpoint_dir=checkpoint_dir, resume=resume, chunk_episodes=chunk,
                         specs=[_rl_task(s) for s in task_file.tasks])
    batch = type(batch)(*[np.asarray(x) for x in batch])
    return _result(prep, batch, task_file, dataset, grid, time.perf_counter() - t0)


def _result(prep, batch, task_file, dataset, grid, wall_s) -> PlanResult:
    return PlanResult(tasks=task_file.tasks, task_file=task_file, start_states=prep.starts,
                      batch=batch, outcomes=outcomes_from_batch(batch, prep, task_file, dataset,
                                                                grid),
                      learner_config=prep.learner_config, reward_config=prep.reward_config,
                      mdp=prep.mdp, compiled=prep.compiled, wall_s=wall_s)


def _path_return(path, length, task_arrays, gamma) -> float:
    """Discounted return of a greedy path (reward of each entered state)."""
    reward = np.asarray(task_arrays.reward)
    states = np.asarray(path)[1: int(length)]
    states = states[states >= 0]
    return float(np.sum(reward[states] * gamma ** np.arange(len(states))))


def run(cfg: PlanConfig, task_file: TaskFile, *, progress: bool = False):
    """data → model → grid → plan; returns ``(dataset, model, fit_info, grid, result)``."""
    dataset = load_dataset(cfg)
    model, info = fit_latent(dataset, cfg, progress=progress)
    grid = build_grid(model, dataset, cfg)
    result = plan(model, dataset, grid, task_file, cfg, progress=progress)
    return dataset, model, info, grid, result


# --------------------------------------------------------------------------------------
# models on disk


def model_dir(path: str | os.PathLike) -> Path:
    """The latent-model checkpoint folder in ``path`` (a run / fit folder or the checkpoint)."""
    path = Path(path).expanduser().resolve()
    if (path / "model").is_dir():
        return path / "model"
    if not path.exists():
        raise JaxlrlError("model folder does not exist", file=path, field="--model")
    return path


def dataset_from_model(model, meta: dict):
    """The training :class:`~jaxlrl.motion.Dataset` stored with a latent-model checkpoint."""
    from jaxlrl.motion import Dataset

    dmeta = meta.get("dataset")
    if not dmeta or "skeleton" not in dmeta:
        raise JaxlrlError("model checkpoint has no dataset description (skeleton, guard frame)",
                          field="dataset")
    a = model.arrays
    std, mean = np.asarray(a.std), np.asarray(a.mean)
    Y = np.asarray(a.y) * std + mean
    return Dataset.from_parts({"Y": Y, "seq_starts": np.asarray(a.seq_starts), "mean": mean,
                               "std": std}, dmeta)


# --------------------------------------------------------------------------------------
# writing a run


def _boxes(spec: TaskSpec) -> list[tuple]:
    return [(spec.target.lo, spec.target.hi, "tab:green")] + [
        (b.lo, b.hi, "tab:red") for b in spec.obstacles]


def write_figures(out: Path, dataset, model, grid, result: PlanResult | None,
                  *, animate: bool = True) -> list[str]:
    """Latent map, reach, Figure-7 panels, punch strips and GIFs into ``out``; returns paths."""
    import matplotlib.pyplot as plt

    from jaxlrl import motion
    from jaxlrl.viz import latent as vlat
    from jaxlrl.viz import motion as vmot
    from jaxlrl.viz import plan as vplan
    from jaxlrl.viz import rl as vrl

    figs = out / "figures"
    figs.mkdir(parents=True, exist_ok=True)
    written = []
    gx, gy = (np.asarray(a) for a in grid.axes)
    var = np.asarray(grid.variance)

    def save(fig, name):
        path = figs / name
        fig.savefig(path, dpi=90, bbox_inches="tight")
        plt.close(fig)
        written.append(str(path))

    save(vlat.plot_latent_map(np.asarray(model.x), np.asarray(dataset.seq_starts),
                              groups=vlat.pattern_groups(dataset), var_grid=(gx, gy, var),
                              title=f"{model.spec.model} latent space (patterns coloured)"),
         "latent_map.png")
    fist_data = np.asarray(motion.fk_numpy(dataset.skeleton, dataset.Y))[
        :, motion.effector_index(dataset.skeleton, "left_fist")]
    boxes = []
    if result is not None:
        for spec in result.tasks:
            boxes += [(b[0], b[1], b[2], f"{spec.name} {'target' if k == 0 else 'obstacle'}")
                      for k, b in enumerate(_boxes(spec))]
    save(vplan.plot_reach(np.asarray(grid.fist), var, boxes=boxes, data_fist=fist_data,
                          forward_min=float(np.quantile(fist_data[:, 2], 0.5))), "reach.png")
    if result is None:
        return written
    T = len(result.tasks)
    ncol = min(T, 4)
    nrow = -(-T // ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(5 * ncol, 4.2 * nrow), squeeze=False)
    for t, (spec, o) in enumerate(zip(result.tasks, result.outcomes)):
        ta = result.compiled[t]
        vrl.plot_greedy_path(gx, gy, var, o.path, target=np.asarray(ta.target),
                             obstacle=np.asarray(ta.obstacle),
                             ax=axes.flat[t],
                             title=f"({spec.name}) success {o.success_rate:.0%}, "
                                   f"{len(o.path) - 1} moves")
    for ax in list(axes.flat)[T:]:
        ax.set_visible(False)
    fig.tight_layout()
    save(fig, "paths.png")
    b = result.batch
    fig = vrl.plot_learning_curves(b.steps, b.returns, groups=b.task_index,
                                   labels=[s.name for s in result.tasks])
    save(fig, "curves.png")
    if animate:
        anim = out / "animations"
        anim.mkdir(exist_ok=True)
        for spec, o in zip(result.tasks, result.outcomes):
            fig = vmot.plot_stick_figures(dataset.skeleton, o.poses, n=min(8, len(o.poses)),
                                          boxes=_boxes(spec),
                                          title=f"task {spec.name}: planned punch")
            save(fig, f"punch_{spec.name}.png")
            path = anim / f"punch_{spec.name}.gif"
            vmot.animate_stick(dataset.skeleton, _hold(o.poses), path, boxes=_boxes(spec),
                               fps=10.0, title=f"task {spec.name}")
            written.append(str(path))
    return written


def _hold(poses: np.ndarray, n: int = 4) -> np.ndarray:
    """Repeats the last pose so the strike is visible at the end of a GIF loop."""
    return np.concatenate([poses, np.repeat(poses[-1:], n, axis=0)])


def export_punches(out: Path, dataset, result: PlanResult) -> list[str]:
    """Each task's best punch as AMC and BVH (grid-step poses, played at the data's rate)."""
    from jaxlrl import motion

    exp = out / "exports"
    exp.mkdir(parents=True, exist_ok=True)
    written = []
    for spec, o in zip(result.tasks, result.outcomes):
        amc = exp / f"punch_{spec.name}.amc"
        bvh = exp / f"punch_{spec.name}.bvh"
        motion.save_amc(amc, dataset.skeleton, o.poses)
        motion.save_bvh(bvh, dataset.skeleton, o.poses, fps=float(dataset.fps))
        written += [str(amc), str(bvh)]
    return written


def summary_table(summary: dict) -> str:
    """A plain-text table of ``summary["tasks"]``."""
    head = f"{'task':<8}{'success':>9}{'episodes':>10}{'moves':>7}{'new pose':>10}{'novelty':>9}"
    lines = [head, "-" * len(head)]
    for r in summary["tasks"]:
        ep = "-" if r["episodes_to_converge"] is None else f"{r['episodes_to_converge']:.0f}"
        pl = "-" if r["path_length"] is None else str(r["path_length"])
        lines.append(f"{r['name']:<8}{r['success_rate']:>9.0%}{ep:>10}{pl:>7}"
                     f"{str(r['terminal_is_new']):>10}{r['terminal_novelty']:>9.2f}")
    if "a_differs_from_b" in summary:
        lines.append(f"(a) solution differs from (b): {summary['a_differs_from_b']}")
    return "\n".join(lines)


def write_run(out: str | os.PathLike, dataset, model, grid, result: PlanResult, *,
              cfg: PlanConfig, extra: dict | None = None, animate: bool = True) -> dict:
    """Figures, animations, AMC/BVH exports, policy checkpoint and ``summary.json``.

    Returns:
      The summary dict that was written.
    """
    from jaxlrl import rl

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    figures = write_figures(out, dataset, model, grid, result, animate=animate)
    exports = export_punches(out, dataset, result)
    specs = [_rl_task(s) for s in result.tasks]
    rl.save_policy(out / "policy", result.batch, result.learner_config, specs,
                   extra={"task_file": result.task_file.to_dict(),
                          "start_states": [int(s) for s in result.start_states]})
    summary = dict(result.summary())
    summary.update(extra or {})
    summary["config"] = cfg.to_dict()
    summary["learner"] = result.learner_config.to_dict()
    summary["figures"] = [str(Path(f).relative_to(out)) for f in figures]
    summary["exports"] = [str(Path(f).relative_to(out)) for f in exports]
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    return summary


def load_run(run_dir: str | os.PathLike):
    """Restores a run written by :func:`write_run`: ``(result, dataset, model, grid)``.

    The grid and the per-task arrays are recomputed from the model and the saved config
    (deterministic); Q-tables, curves and paths come from the policy checkpoint.
    """
    from jaxlrl import latent, rl

    run_dir = Path(run_dir)
    cfg_path = run_dir / "config.json"
    if not cfg_path.is_file():
        raise JaxlrlError("not a run folder: config.json is missing", file=run_dir)
    try:
        saved = json.loads(cfg_path.read_text())
        cfg = PlanConfig.from_dict(saved["config"])
        task_file = parse_task_dict({**saved["tasks"], "offset": [0.0, 0.0, 0.0]},
                                    file=str(cfg_path))
    except (json.JSONDecodeError, KeyError, TypeError) as err:
        raise JaxlrlError(f"unreadable run config: {err}", file=cfg_path) from None
    mdir = model_dir(saved.get("model") or run_dir)
    model, meta = latent.load_model(mdir)
    dataset = dataset_from_model(model, meta)
    grid = build_grid(model, dataset, cfg)
    batch, _, _ = rl.load_policy(run_dir / "policy")
    prep = prepare_tasks(model, dataset, grid, task_file, cfg)
    if int(np.shape(batch.q)[0]) != len(task_file.tasks) * prep.seeds:
        raise JaxlrlError("policy checkpoint does not match the run's tasks × seeds",
                          file=run_dir / "policy")
    return _result(prep, batch, task_file, dataset, grid, 0.0), dataset, model, grid
