"""The cGPLVM-RL pipeline (the paper's Figure 4): data → latent model → grid → tasks →
batched learners → best trace per task → poses Y* → FK.

* :mod:`~jaxlrl.pipeline.config` — :class:`PlanConfig`, the defaults, the paper's tasks;
* :mod:`~jaxlrl.pipeline.taskfile` — task files (TOML/JSON) → :class:`jaxlrl.rl.Task`;
* :mod:`~jaxlrl.pipeline.fitting` — the dataset and the latent-model fit;
* :mod:`~jaxlrl.pipeline.space` — the planning state space (latent grid + FK);
* :mod:`~jaxlrl.pipeline.plan` — tasks → MDP → learners → outcomes;
* :mod:`~jaxlrl.pipeline.metrics` — novelty, joint steps, path return, smoothness;
* :mod:`~jaxlrl.pipeline.rundir` — :class:`RunDir`, the one owner of a run folder;
* :mod:`~jaxlrl.pipeline.figures` — a run's figures and animations;
* :mod:`~jaxlrl.pipeline.inspect` — motion data at a glance (``jaxlrl inspect``);
* :mod:`~jaxlrl.pipeline.runs` — whole runs (what the commands call).

Everything returned is arrays (numpy) so notebooks and experiment scripts can use the
results directly.
"""

from jaxlrl.pipeline.config import (
    CONFIDENT_QUANTILE,
    DATA_SOURCES,
    DEFAULT_GRID_MARGIN,
    DEFAULT_GRID_SHAPE,
    DEFAULT_MAX_MOVE_STEP,
    DEFAULT_MODEL,
    DEFAULT_SEEDS,
    DEMO_FIT_ITERS,
    MODELS,
    PAPER_READING_NOTE,
    PAPER_TASKS,
    PLAN_LEARNER_DEFAULTS,
    PLAN_REWARD_DEFAULTS,
    SOLVERS,
    PlanConfig,
    demo_task_file,
    learner_config,
    paper_task_file,
    reward_config,
)
from jaxlrl.pipeline.coords import (
    DATA_READING,
    PAPER_READING,
    READINGS,
    Reading,
    box_counts,
    to_reading,
)
from jaxlrl.pipeline.figures import task_boxes, write_figures, write_latent_map
from jaxlrl.pipeline.fitting import (
    FitOutcome,
    ModelSource,
    dataset_from_model,
    fit_into,
    fit_latent,
    fit_metrics,
    info_dict,
    load_dataset,
    load_model_and_dataset,
    model_dir,
)
from jaxlrl.pipeline.inspect import inspect_motion, inspect_text
from jaxlrl.pipeline.metrics import (
    joint_step,
    move_steps,
    novelty,
    path_return,
    path_smoothness,
    pose_steps,
    terminal_novelty,
)
from jaxlrl.pipeline.plan import (
    PlanResult,
    PreparedTasks,
    TaskOutcome,
    dp_batch,
    outcomes_from_batch,
    plan,
    plan_result,
    prepare_tasks,
    resolve_start,
    summary_table,
    task_mdp,
)
from jaxlrl.pipeline.restore import LoadedRun, load_run
from jaxlrl.pipeline.rundir import CONFIG_FILE, SUMMARY_FILE, RunDir
from jaxlrl.pipeline.runs import demo_run, fit_run, plan_run, render_run, run, write_run
from jaxlrl.pipeline.space import (
    LatentGrid,
    build_grid,
    confidence_reference,
    grid_state,
    make_grid,
    variance_grid,
)
from jaxlrl.pipeline.taskfile import (
    Start,
    TaskFile,
    box_dict,
    load_task_file,
    parse_task_dict,
    task_dict,
)

__all__ = [
    "CONFIDENT_QUANTILE",
    "DATA_READING",
    "PAPER_READING",
    "READINGS",
    "Reading",
    "box_counts",
    "to_reading",
    "CONFIG_FILE",
    "DATA_SOURCES",
    "DEFAULT_GRID_MARGIN",
    "DEFAULT_GRID_SHAPE",
    "DEFAULT_MAX_MOVE_STEP",
    "DEFAULT_MODEL",
    "DEFAULT_SEEDS",
    "DEMO_FIT_ITERS",
    "PAPER_READING_NOTE",
    "MODELS",
    "PAPER_TASKS",
    "PLAN_LEARNER_DEFAULTS",
    "PLAN_REWARD_DEFAULTS",
    "SUMMARY_FILE",
    "FitOutcome",
    "LatentGrid",
    "LoadedRun",
    "ModelSource",
    "PlanConfig",
    "PlanResult",
    "PreparedTasks",
    "RunDir",
    "Start",
    "TaskFile",
    "TaskOutcome",
    "box_dict",
    "build_grid",
    "dataset_from_model",
    "demo_run",
    "demo_task_file",
    "fit_into",
    "fit_latent",
    "fit_metrics",
    "fit_run",
    "grid_state",
    "info_dict",
    "inspect_motion",
    "inspect_text",
    "joint_step",
    "learner_config",
    "load_dataset",
    "load_model_and_dataset",
    "load_run",
    "load_task_file",
    "confidence_reference",
    "make_grid",
    "model_dir",
    "move_steps",
    "novelty",
    "outcomes_from_batch",
    "paper_task_file",
    "parse_task_dict",
    "path_return",
    "path_smoothness",
    "plan",
    "plan_result",
    "plan_run",
    "pose_steps",
    "prepare_tasks",
    "render_run",
    "resolve_start",
    "task_mdp",
    "reward_config",
    "run",
    "summary_table",
    "dp_batch",
    "SOLVERS",
    "task_boxes",
    "task_dict",
    "terminal_novelty",
    "variance_grid",
    "write_figures",
    "write_latent_map",
    "write_run",
]
