"""Run configuration: :class:`PlanConfig` (saved as ``config.json`` with every run), the
defaults every command reads (defined once here), and the paper's Experiment-2 tasks.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from numbers import Integral, Real
from typing import Any, NamedTuple

from jaxlrl.errors import JaxlrlError
from jaxlrl.latent import MODELS, FitConfig
from jaxlrl.motion import DataSource
from jaxlrl.pipeline.taskfile import TaskFile, parse_task_dict
from jaxlrl.rl import LearnerConfig, RewardConfig

__all__ = [
    "CONFIDENT_QUANTILE",
    "DATA_SOURCES",
    "DEFAULT_GRID_CELLS_PER_STEP",
    "DEFAULT_GRID_MARGIN",
    "DEFAULT_GRID_SHAPE",
    "DEFAULT_MAX_MOVE_STEP",
    "DEFAULT_MODEL",
    "DEFAULT_MOVE_LIMIT_RULE",
    "DEFAULT_SEEDS",
    "DEMO_FIT_ITERS",
    "GRID_RULE_CAP",
    "GRID_RULE_FLOOR",
    "PAPER_READING_NOTE",
    "MODELS",
    "MOVE_LIMIT_KEEP",
    "MOVE_LIMIT_RULES",
    "PAPER_TASKS",
    "PLAN_LEARNER_DEFAULTS",
    "PLAN_REWARD_DEFAULTS",
    "PlanConfig",
    "RunSettings",
    "SOLVERS",
    "check_max_move_step",
    "demo_task_file",
    "learner_config",
    "paper_task_file",
    "plan_config",
    "reward_config",
    "run_settings",
]

#: Latent grid ``(nx, ny)`` the learners plan on (the paper gives none; 60 × 48: with the
#: move limit below, the coarsest grid on which every paper task has a confident route on
#: both datasets — README, "Choices").
DEFAULT_GRID_SHAPE: tuple[int, int] = (60, 48)
#: The grid rule (:func:`jaxlrl.pipeline.space.data_grid_shape`): grid cells per median step
#: between consecutive training latents, per axis, and the floor and cap of the per-axis count.
DEFAULT_GRID_CELLS_PER_STEP: float = 2.0
GRID_RULE_FLOOR: int = 20
GRID_RULE_CAP: int = 120
#: Largest pose change of one grid move, in the data's median frame steps (RMS joint
#: displacement of the two grid poses): longer moves are stays (``rl.limit_moves``).
DEFAULT_MAX_MOVE_STEP: float = 2.0
#: How the move limit is applied (``PlanConfig.move_limit_rule``): ``"connected"`` raises
#: ``max_move_step`` where it would leave no piece of the confident region with half of its
#: states (:func:`jaxlrl.rl.connected_move_limit`); ``"fixed"`` applies it as given.
MOVE_LIMIT_RULES: tuple[str, ...] = ("connected", "fixed")
DEFAULT_MOVE_LIMIT_RULE: str = "connected"
#: Share of the confident region the limited move graph's largest piece must keep (a
#: majority: the limit cuts jumps off the region, not the region apart).
MOVE_LIMIT_KEEP: float = 0.5
#: Fraction of the latent bounding box the grid extends past it on every side.
DEFAULT_GRID_MARGIN: float = 0.1
#: Learners (seeds) per task.
DEFAULT_SEEDS: int = 32
#: Latent model of a run unless another is chosen (one of :data:`MODELS`).
DEFAULT_MODEL: str = "gpdm"
#: GPDM optimiser iterations of ``jaxlrl demo`` (the experiments' budget: the demo plans on the
#: same GPDM as Experiment 2's embedded-data row). A stated cap, not convergence: the demo's
#: GPDM does not meet the convergence test within the fitter's 1000 either (docs/benchmarks.md,
#: "The demo"), so ``fit.json`` says ``stop_reason: iteration_cap``.
DEMO_FIT_ITERS: int = 200
#: Where the training data comes from.
DATA_SOURCES: tuple[str, ...] = ("synthetic", "cmu")
#: How a plan is found: ``"sarsa"`` (the paper's batched SARSA(λ) learners, the default) or
#: ``"dp"`` (value iteration on the same rewards: the exact optimum, one "learner" per task).
SOLVERS: tuple[str, ...] = ("sarsa", "dp")

#: Learner settings the planner uses unless a config or task file overrides them: the paper's
#: Figure 1 SARSA(λ) (accumulating traces) with the choices the paper leaves open made by the
#: calibration in docs/choices.md: optimistic initial values from each task's reach bound
#: (``rl.reach_bound``: an upper bound of the optimum, so every untried move toward the target
#: looks best until tried), α = 1 and λ = 0 (one-step backups of a deterministic MDP),
#: γ = 0.99 (a confident detour of a dozen moves stays worth more than a short cut through
#: unsupported poses), ε = 0: the optimistic start is the exploration, ties are broken at
#: random (an ε-exploratory move's value, backed up on-policy with α = 1, can put a value
#: below the optimum where no greedy learner looks again: docs/choices.md). The episode
#: budget adapts
#: (``budget="adaptive"``): learning goes on block by block until, for every task, 95 % of
#: the learners' greedy paths reach with returns steady within 1 % for 50 episodes, up to 1000
#: episodes (the paper's fixed budget: a stated ``episodes`` without ``budget``, e.g.
#: ``--episodes 200``).
#: ``jaxlrl.rl.LearnerConfig()`` keeps the paper's constant α = 0.3, ε = 0.1 and ``Q = 0``.
#: The sparse (ring-buffer) trace is exact to the trace tolerance (tested against dense) and
#: several times faster on CPU.
PLAN_LEARNER_DEFAULTS: dict = {  # docs/choices.md: reach-bound Q, α = 1, λ = 0, ε = 0
    "impl": "sparse",
    "q_init": 10.0,
    "q_init_rule": "reach_bound",
    "lam": 0.0,
    "gamma": 0.99,
    "alpha": 1.0,
    "epsilon": 0.0,
    "epsilon_decay": 1.0,
    "budget": "adaptive",
    "episodes": 1000,
    "settle_window": 50,
    "settle_fraction": 0.95,
    "settle_rtol": 0.01,
}
#: Reward settings the planner uses unless overridden: the variance term is 0 on confident
#: poses (at most the 95th percentile of the grid variance at the training data,
#: :data:`CONFIDENT_QUANTILE`, :func:`~jaxlrl.pipeline.space.confidence_reference`), costs
#: ``confidence_penalty`` = 1 (a tenth of the target reward, the paper's "negative value with
#: big magnitude") on every less confident state and falls further on a log scale to -2 at
#: the least confident grid state. ``experiments/calibrate.py`` measures the choice against
#: the penalty: without it the exact optimum cuts through unsupported poses; larger penalties
#: make the optimum a long confident detour the learners find less often.
#: The direct-strike preference is ``strike_cost`` (closing on the target soonest);
#: ``line_cost`` (closing along the straight line) stays 0: chosen on CMU 13_17 alone it made
#: the held-out embedded data's optima less direct (``experiments/directness.py``).
PLAN_REWARD_DEFAULTS: dict = {  # docs/choices.md: direct strikes (strike_cost, line_cost)
    "variance_scale": "excess",
    "variance_weight": 1.0,
    "confidence_penalty": 1.0,
    "strike_cost": 0.03,
    "line_cost": 0.0,
}

#: A grid state is confident when its GP variance is at most this quantile of the grid
#: variance at the training data (the reference of the ``"excess"`` variance reward, and the
#: bound the planned paths are measured against: ``path_variance_quantile``).
CONFIDENT_QUANTILE = 0.95

#: The paper's four Experiment-2 tasks (Figure 7 a–d), as the paper gives them; task files read
#: them as inches from the pelvis (:data:`jaxlrl.pipeline.coords.PAPER_READING`).
PAPER_TASKS: tuple[dict, ...] = (
    {
        "name": "a",
        "target": {"min": [-2, 12, 18], "max": [2, 15, 23]},
        "obstacles": [{"min": [-2, 12, 18], "max": [0, 15, 23]}],
    },
    {"name": "b", "target": {"min": [-2, 12, 18], "max": [0, 15, 23]}},
    {"name": "c", "target": {"min": [-2, 15, 18], "max": [2, 16, 23]}},
    {"name": "d", "target": {"min": [-2, 18, 18], "max": [0, 20, 23]}},
)

#: How ``jaxlrl demo`` and the experiments read the paper's boxes: as written, no offset.
PAPER_READING_NOTE = (
    "the paper's boxes as written, read as inches from the pelvis (y up, +z the facing "
    "direction; README, 'The paper's coordinates'), offset (0, 0, 0)"
)


def _settings_error(kind: str, err: TypeError, names: set[str], given: dict) -> JaxlrlError:
    unknown = sorted(set(given) - names)
    what = f"unknown {kind} setting(s) {unknown}" if unknown else f"bad {kind} settings: {err}"
    return JaxlrlError(what, field=kind)


def learner_config(
    overrides: dict | None = None, *, base: LearnerConfig | None = None
) -> LearnerConfig:
    """A :class:`~jaxlrl.rl.LearnerConfig` from overrides of ``base`` (default: the planner's
    defaults, :data:`PLAN_LEARNER_DEFAULTS`). Overrides that state ``episodes`` without
    ``budget`` mean a fixed budget of that many episodes.

    Raises:
      JaxlrlError: an unknown field (named) or a bad value.
    """
    overrides = dict(overrides or {})
    if "episodes" in overrides and "budget" not in overrides:
        overrides["budget"] = "fixed"  # a stated episode count is a fixed budget
    try:
        if base is None:
            return LearnerConfig(**{**PLAN_LEARNER_DEFAULTS, **overrides})
        return dataclasses.replace(base, **overrides)
    except TypeError as err:
        names = {f.name for f in dataclasses.fields(LearnerConfig)}
        raise _settings_error("learner", err, names, overrides) from None


def reward_config(
    overrides: dict | None = None, *, base: RewardConfig | None = None
) -> RewardConfig:
    """A :class:`~jaxlrl.rl.RewardConfig` from overrides of ``base`` (default: the planner's
    defaults, :data:`PLAN_REWARD_DEFAULTS`).

    Raises:
      JaxlrlError: an unknown field (named) or a bad value.
    """
    overrides = dict(overrides or {})
    try:
        if base is None:
            return RewardConfig(**{**PLAN_REWARD_DEFAULTS, **overrides})
        return dataclasses.replace(base, **overrides)
    except TypeError as err:
        names = {f.name for f in dataclasses.fields(RewardConfig)}
        raise _settings_error("reward", err, names, overrides) from None


def check_max_move_step(value: Any, *, field: str = "max_move_step") -> float | None:
    """The move limit: a finite number of frame steps > 0, or ``None`` (no limit).

    Raises:
      JaxlrlError: anything else (naming ``field``).
    """
    if value is None:
        return None
    if (
        isinstance(value, bool)
        or not isinstance(value, Real)
        or not (math.isfinite(value) and value > 0)
    ):
        raise JaxlrlError(
            f"expected a number > 0 (frame steps) or None, got {value!r}", field=field
        )
    return float(value)


#: :class:`PlanConfig`'s schema: field -> (accepted types, ``None`` allowed, at least 1).
#: Checked on every construction (from Python, the command line or ``config.json``).
_SCHEMA: dict[str, tuple[tuple[type, ...], bool, bool]] = {
    "data": ((str, dict, DataSource), False, False),
    "asf": ((str,), True, False),
    "amc": ((list, tuple), False, False),
    "data_seed": ((Integral,), False, False),
    "data_variations": ((Integral,), False, True),
    "model": ((str,), False, False),
    "latent_dim": ((Integral,), False, True),
    "fit_iters": ((Integral,), True, True),
    "fit_seed": ((Integral,), False, False),
    "grid_shape": ((list, tuple), False, False),
    "grid_margin": ((Real,), False, False),
    "confidence_grid": ((list, tuple), True, False),
    "max_move_step": ((Real,), True, False),
    "move_limit_rule": ((str,), False, False),
    "seeds": ((Integral,), False, True),
    "learner": ((dict, LearnerConfig), False, False),
    "reward": ((dict, RewardConfig), False, False),
    "solver": ((str,), False, False),
}


def _type_name(t: type) -> str:
    return {Integral: "int", Real: "number"}.get(t, t.__name__)


def _check_schema(values: dict) -> None:
    """Types and lower bounds of :class:`PlanConfig`'s fields (:data:`_SCHEMA`)."""
    for key, (types, nullable, positive) in _SCHEMA.items():
        value = values[key]
        if value is None and nullable:
            continue
        if isinstance(value, bool) or not isinstance(value, types):
            names = " or ".join(dict.fromkeys(_type_name(t) for t in types))
            raise JaxlrlError(f"expected {names}, got {value!r:.80}", field=key)
        if positive and value < 1:
            raise JaxlrlError(f"expected a positive integer, got {value}", field=key)
    if not all(isinstance(a, str) for a in values["amc"]):
        raise JaxlrlError("expected a list of file names", field="amc")
    g = values["grid_shape"]
    if len(g) != 2 or not all(isinstance(n, Integral) and not isinstance(n, bool) for n in g):
        raise JaxlrlError(f"expected two integer grid sizes, got {g!r:.80}", field="grid_shape")
    c = values["confidence_grid"]
    if c is not None and (
        len(c) != 2
        or not all(isinstance(n, Integral) and not isinstance(n, bool) and n >= 2 for n in c)
    ):
        raise JaxlrlError(
            f"expected two integer grid sizes >= 2 or none, got {c!r:.80}", field="confidence_grid"
        )


@dataclasses.dataclass(frozen=True)
class PlanConfig:
    """Everything a run depends on (saved as ``config.json``).

    Attributes:
      data: a :class:`~jaxlrl.motion.DataSource` (embedded, ASF/AMC or BVH; a dict in
        ``config.json``), or the older names ``"synthetic"`` (embedded generator) and
        ``"cmu"`` (``asf`` + ``amc`` files); :attr:`source` reads either.
      asf, amc: CMU skeleton and takes (``data="cmu"``).
      data_seed: generator seed.
      data_variations: generator sequences per pattern.
      model: latent model kind (one of :data:`MODELS`).
      latent_dim: Q (the grid needs 2).
      fit_iters: optimiser iterations (``None``: the fitter's default).
      fit_seed: fit seed (restarts, initial noise).
      grid_shape: (nx, ny) grid over the latent bounding box.
      grid_margin: fraction of the bounding box added on each side.
      confidence_grid: (nx, ny) of the grid over the same box the confidence reference is
        measured on (:func:`~jaxlrl.pipeline.space.confidence_reference`), whatever grid is
        planned on; ``None`` (the default, what ``config.json`` files without the key mean):
        the planning grid itself.
      max_move_step: largest pose change of one grid move in the data's median frame steps
        (RMS joint displacement between the two grid poses); a longer move is a stay, like a
        move off the grid. ``None``: no limit (what ``config.json`` files of older runs mean).
      move_limit_rule: one of :data:`MOVE_LIMIT_RULES`: ``"connected"`` (the default) plans
        with ``max_move_step`` unless it leaves no piece of the confident region with
        :data:`MOVE_LIMIT_KEEP` of its states, and then with the least limit that does;
        ``"fixed"`` (what ``config.json`` files without the key mean) with ``max_move_step``.
      seeds: learners per task.
      learner: the learners' settings; a dict is read as overrides of
        :data:`PLAN_LEARNER_DEFAULTS` (what ``config.json`` files of older runs hold).
      reward: the reward settings; a dict is read as overrides of
        :data:`PLAN_REWARD_DEFAULTS`.
      solver: one of :data:`SOLVERS` (``"dp"``: the exact optimum instead of learners).
    """

    data: str | DataSource = "synthetic"
    asf: str | None = None
    amc: tuple[str, ...] = ()
    data_seed: int = 0
    data_variations: int = 10
    model: str = DEFAULT_MODEL
    latent_dim: int = 2
    fit_iters: int | None = None
    fit_seed: int = 0
    grid_shape: tuple[int, int] = DEFAULT_GRID_SHAPE
    grid_margin: float = DEFAULT_GRID_MARGIN
    confidence_grid: tuple[int, int] | None = None
    max_move_step: float | None = DEFAULT_MAX_MOVE_STEP
    move_limit_rule: str = DEFAULT_MOVE_LIMIT_RULE
    seeds: int = DEFAULT_SEEDS
    learner: LearnerConfig = dataclasses.field(default_factory=learner_config)
    reward: RewardConfig = dataclasses.field(default_factory=reward_config)
    solver: str = "sarsa"

    def __post_init__(self):
        _check_schema({f.name: getattr(self, f.name) for f in dataclasses.fields(self)})
        if isinstance(self.data, dict):
            object.__setattr__(self, "data", DataSource.from_dict(self.data))
        self._check()
        object.__setattr__(self, "amc", tuple(str(a) for a in self.amc))
        object.__setattr__(self, "grid_shape", tuple(int(n) for n in self.grid_shape))
        if self.confidence_grid is not None:
            object.__setattr__(self, "confidence_grid", tuple(int(n) for n in self.confidence_grid))
        if isinstance(self.learner, dict):
            object.__setattr__(self, "learner", learner_config(self.learner))
        if isinstance(self.reward, dict):
            object.__setattr__(self, "reward", reward_config(self.reward))
        if not isinstance(self.learner, LearnerConfig):
            raise JaxlrlError(f"expected a LearnerConfig, got {self.learner!r}", field="learner")
        if not isinstance(self.reward, RewardConfig):
            raise JaxlrlError(f"expected a RewardConfig, got {self.reward!r}", field="reward")

    def _check(self) -> None:
        if not isinstance(self.data, DataSource) and self.data not in DATA_SOURCES:
            raise JaxlrlError(
                f"expected 'synthetic', 'cmu' or a table of data settings, got {self.data!r:.80}",
                field="data",
            )
        if self.data == "cmu" and (not self.asf or not self.amc):
            raise JaxlrlError(
                "data='cmu' needs an ASF file and at least one AMC file", field="asf/amc"
            )
        if self.solver not in SOLVERS:
            raise JaxlrlError(
                f"expected one of {', '.join(SOLVERS)}, got {self.solver!r}", field="solver"
            )
        if self.model not in MODELS:
            raise JaxlrlError(
                f"expected one of {', '.join(MODELS)}, got {self.model!r}", field="model"
            )
        if self.latent_dim != 2:
            raise JaxlrlError(
                f"the planning grid is 2-D: latent_dim must be 2, got {self.latent_dim}",
                field="latent_dim",
            )
        if len(self.grid_shape) != 2 or any(int(n) < 2 for n in self.grid_shape):
            raise JaxlrlError(
                f"expected two grid sizes >= 2, got {self.grid_shape!r}", field="grid_shape"
            )
        if not (math.isfinite(self.grid_margin) and self.grid_margin >= 0):
            raise JaxlrlError(
                f"expected a margin >= 0, got {self.grid_margin!r}", field="grid_margin"
            )
        check_max_move_step(self.max_move_step)
        if self.move_limit_rule not in MOVE_LIMIT_RULES:
            raise JaxlrlError(
                f"expected one of {', '.join(MOVE_LIMIT_RULES)}, got {self.move_limit_rule!r:.80}",
                field="move_limit_rule",
            )

    @property
    def source(self) -> DataSource:
        """The :class:`~jaxlrl.motion.DataSource` of this run's data."""
        if isinstance(self.data, DataSource):
            return self.data
        if self.data == "cmu":
            return DataSource(kind="asf_amc", asf=self.asf, amc=self.amc)
        return DataSource(kind="embedded", seed=self.data_seed, variations=self.data_variations)

    def fit_config(self) -> FitConfig:
        """The :class:`~jaxlrl.latent.FitConfig` of this run's latent model."""
        kwargs: dict[str, Any] = {
            "model": self.model,
            "latent_dim": self.latent_dim,
            "seed": self.fit_seed,
        }
        if self.fit_iters is not None:
            kwargs["iters"] = self.fit_iters
        return FitConfig(**kwargs)

    def to_dict(self) -> dict:
        """JSON-ready dict (learner and reward written in full)."""
        d = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        d["amc"] = list(self.amc)
        if isinstance(self.data, DataSource):
            d["data"] = self.data.to_dict()
        d["grid_shape"] = list(self.grid_shape)
        if self.confidence_grid is not None:
            d["confidence_grid"] = list(self.confidence_grid)
        d["learner"] = self.learner.to_dict()
        d["reward"] = self.reward.to_dict()
        return d

    @classmethod
    def from_dict(cls, d: dict) -> PlanConfig:
        """Inverse of :meth:`to_dict`; also reads older files (learner/reward as overrides,
        no ``max_move_step`` or ``move_limit_rule``; a reward written in full without
        ``line_cost``: planned without it).

        Raises:
          JaxlrlError: unknown keys (named), here or in ``learner`` / ``reward``; a value of
            the wrong type or range (the field named; the same checks as construction).
        """
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = set(d) - names
        if unknown:
            raise JaxlrlError(f"unknown config key(s) {sorted(unknown)}", field="config")
        d = dict(d)
        d.setdefault("max_move_step", None)  # older runs planned without a move limit
        d.setdefault("move_limit_rule", "fixed")  # or with the limit as given
        d.setdefault("confidence_grid", None)  # the reference on the planning grid
        reward = d.get("reward")
        full = {f.name for f in dataclasses.fields(RewardConfig)} - {"line_cost"}
        if isinstance(reward, dict) and full <= set(reward) and "line_cost" not in reward:
            d["reward"] = {**reward, "line_cost": 0.0}  # written in full before line_cost
        return cls(**d)  # every field checked by the one schema (__post_init__)


def paper_task_file(
    offset: Sequence[float] = (0.0, 0.0, 0.0), seeds: int | None = None
) -> TaskFile:
    """The paper's four tasks (inches from the pelvis), shifted by a stated ``offset`` (inches;
    an option for other data, never a default)."""
    return parse_task_dict(
        {
            "task": [dict(t) for t in PAPER_TASKS],
            "offset": list(offset),
            **({"seeds": seeds} if seeds else {}),
        },
        file="<paper tasks>",
    )


def demo_task_file(seeds: int | None = DEFAULT_SEEDS) -> TaskFile:
    """The paper's four tasks as written, in its reading (what ``jaxlrl demo`` plans)."""
    return paper_task_file(seeds=seeds)


class RunSettings(NamedTuple):
    """What the learners of a run use once the task file's settings are applied
    (:func:`run_settings`)."""

    learner: LearnerConfig
    reward: RewardConfig
    seeds: int  # learners per task asked for (``solver="dp"`` plans one per task)


def run_settings(cfg: PlanConfig, task_file: TaskFile) -> RunSettings:
    """The one merge of a config and a task file: the file's ``[learner]`` / ``[reward]``
    tables over the config's settings, and its ``seeds`` (when it states them) over the
    config's.

    Raises:
      JaxlrlError: a bad learner/reward setting, naming the task file and the field.
    """
    try:
        learner = learner_config(task_file.learner, base=cfg.learner)
        reward = reward_config(task_file.reward, base=cfg.reward)
    except JaxlrlError as err:
        raise JaxlrlError(err.message, file=task_file.source, field=err.field) from None
    return RunSettings(learner, reward, int(task_file.seeds or cfg.seeds))


def plan_config(task_file: TaskFile, **options: Any) -> tuple[PlanConfig, TaskFile]:
    """A run's :class:`PlanConfig` from the options its caller states (command-line flags,
    a sweep cell) and its task file: the one place where they meet the defaults.

    Precedence, stated once: an option given here > the task file (its ``seeds`` and its
    ``[data]`` source) > :class:`PlanConfig`'s defaults. The task file's ``[learner]`` and
    ``[reward]`` tables are applied over the config's settings when the run starts
    (:func:`run_settings`). A stated ``seeds`` is written into the returned task file too,
    so config and tasks agree; ``seeds=None`` is "not stated".

    Args:
      task_file: the run's tasks.
      options: :class:`PlanConfig` fields.

    Returns:
      ``(config, task file)``.

    Raises:
      JaxlrlError: an unknown option or a bad value (the field named).
    """
    names = {f.name for f in dataclasses.fields(PlanConfig)}
    unknown = sorted(set(options) - names)
    if unknown:
        raise JaxlrlError(f"unknown config option(s) {unknown}", field=unknown[0])
    options = dict(options)
    seeds = options.pop("seeds", None)
    if seeds is not None:
        options["seeds"] = seeds
        task_file = task_file.with_seeds(seeds)
    elif task_file.seeds:
        options["seeds"] = task_file.seeds
    if task_file.data is not None:
        options.setdefault("data", task_file.data)
    return PlanConfig(**options), task_file
