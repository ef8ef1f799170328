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
* :mod:`~jaxlrl.pipeline.runs` — whole runs (what the commands call).

Everything returned is arrays (numpy) so notebooks and experiment scripts can use the
results directly.
"""
from jaxlrl.pipeline.config import CMU_OFFSET_NOTE as CMU_OFFSET_NOTE
from jaxlrl.pipeline.config import DATA_SOURCES as DATA_SOURCES
from jaxlrl.pipeline.config import DEFAULT_GRID_MARGIN as DEFAULT_GRID_MARGIN
from jaxlrl.pipeline.config import DEFAULT_GRID_SHAPE as DEFAULT_GRID_SHAPE
from jaxlrl.pipeline.config import DEFAULT_MODEL as DEFAULT_MODEL
from jaxlrl.pipeline.config import DEFAULT_SEEDS as DEFAULT_SEEDS
from jaxlrl.pipeline.config import DEMO_FIT_ITERS as DEMO_FIT_ITERS
from jaxlrl.pipeline.config import DEMO_OFFSET as DEMO_OFFSET
from jaxlrl.pipeline.config import DEMO_OFFSET_NOTE as DEMO_OFFSET_NOTE
from jaxlrl.pipeline.config import MODELS as MODELS
from jaxlrl.pipeline.config import PAPER_TASKS as PAPER_TASKS
from jaxlrl.pipeline.config import PLAN_LEARNER_DEFAULTS as PLAN_LEARNER_DEFAULTS
from jaxlrl.pipeline.config import PLAN_REWARD_DEFAULTS as PLAN_REWARD_DEFAULTS
from jaxlrl.pipeline.config import PlanConfig as PlanConfig
from jaxlrl.pipeline.config import demo_task_file as demo_task_file
from jaxlrl.pipeline.config import learner_config as learner_config
from jaxlrl.pipeline.config import paper_task_file as paper_task_file
from jaxlrl.pipeline.config import reward_config as reward_config
from jaxlrl.pipeline.figures import task_boxes as task_boxes
from jaxlrl.pipeline.figures import write_figures as write_figures
from jaxlrl.pipeline.figures import write_latent_map as write_latent_map
from jaxlrl.pipeline.fitting import FitOutcome as FitOutcome
from jaxlrl.pipeline.fitting import ModelSource as ModelSource
from jaxlrl.pipeline.fitting import dataset_from_model as dataset_from_model
from jaxlrl.pipeline.fitting import fit_into as fit_into
from jaxlrl.pipeline.fitting import fit_latent as fit_latent
from jaxlrl.pipeline.fitting import fit_metrics as fit_metrics
from jaxlrl.pipeline.fitting import info_dict as info_dict
from jaxlrl.pipeline.fitting import load_dataset as load_dataset
from jaxlrl.pipeline.fitting import load_model_and_dataset as load_model_and_dataset
from jaxlrl.pipeline.metrics import joint_step as joint_step
from jaxlrl.pipeline.metrics import novelty as novelty
from jaxlrl.pipeline.metrics import path_return as path_return
from jaxlrl.pipeline.metrics import path_smoothness as path_smoothness
from jaxlrl.pipeline.metrics import pose_steps as pose_steps
from jaxlrl.pipeline.metrics import terminal_novelty as terminal_novelty
from jaxlrl.pipeline.plan import PlanResult as PlanResult
from jaxlrl.pipeline.plan import PreparedTasks as PreparedTasks
from jaxlrl.pipeline.plan import TaskOutcome as TaskOutcome
from jaxlrl.pipeline.plan import choose_offset as choose_offset
from jaxlrl.pipeline.plan import outcomes_from_batch as outcomes_from_batch
from jaxlrl.pipeline.plan import plan as plan
from jaxlrl.pipeline.plan import plan_result as plan_result
from jaxlrl.pipeline.plan import prepare_tasks as prepare_tasks
from jaxlrl.pipeline.plan import resolve_start as resolve_start
from jaxlrl.pipeline.plan import summary_table as summary_table
from jaxlrl.pipeline.rundir import CONFIG_FILE as CONFIG_FILE
from jaxlrl.pipeline.rundir import SUMMARY_FILE as SUMMARY_FILE
from jaxlrl.pipeline.rundir import RunDir as RunDir
from jaxlrl.pipeline.rundir import model_dir as model_dir
from jaxlrl.pipeline.runs import LoadedRun as LoadedRun
from jaxlrl.pipeline.runs import demo_run as demo_run
from jaxlrl.pipeline.runs import fit_run as fit_run
from jaxlrl.pipeline.runs import load_run as load_run
from jaxlrl.pipeline.runs import plan_run as plan_run
from jaxlrl.pipeline.runs import render_run as render_run
from jaxlrl.pipeline.runs import run as run
from jaxlrl.pipeline.runs import write_run as write_run
from jaxlrl.pipeline.space import LatentGrid as LatentGrid
from jaxlrl.pipeline.space import build_grid as build_grid
from jaxlrl.pipeline.space import grid_state as grid_state
from jaxlrl.pipeline.space import make_grid as make_grid
from jaxlrl.pipeline.space import variance_grid as variance_grid
from jaxlrl.pipeline.taskfile import Start as Start
from jaxlrl.pipeline.taskfile import TaskFile as TaskFile
from jaxlrl.pipeline.taskfile import box_dict as box_dict
from jaxlrl.pipeline.taskfile import load_task_file as load_task_file
from jaxlrl.pipeline.taskfile import parse_task_dict as parse_task_dict
from jaxlrl.pipeline.taskfile import task_dict as task_dict

__all__ = [
    "CMU_OFFSET_NOTE", "CONFIG_FILE", "DATA_SOURCES", "DEFAULT_GRID_MARGIN",
    "DEFAULT_GRID_SHAPE", "DEFAULT_MODEL", "DEFAULT_SEEDS", "DEMO_FIT_ITERS", "DEMO_OFFSET",
    "DEMO_OFFSET_NOTE", "MODELS", "PAPER_TASKS", "PLAN_LEARNER_DEFAULTS",
    "PLAN_REWARD_DEFAULTS", "SUMMARY_FILE",
    "FitOutcome", "LatentGrid", "LoadedRun", "ModelSource", "PlanConfig", "PlanResult",
    "PreparedTasks", "RunDir", "Start", "TaskFile", "TaskOutcome",
    "box_dict", "build_grid", "choose_offset", "dataset_from_model", "demo_run",
    "demo_task_file", "fit_into", "fit_latent", "fit_metrics", "fit_run", "grid_state",
    "info_dict", "joint_step", "learner_config", "load_dataset", "load_model_and_dataset",
    "load_run", "load_task_file", "make_grid", "model_dir", "novelty", "outcomes_from_batch",
    "paper_task_file", "parse_task_dict", "path_return", "path_smoothness", "plan",
    "plan_result", "plan_run", "pose_steps", "prepare_tasks", "render_run", "resolve_start",
    "reward_config", "run", "summary_table", "task_boxes", "task_dict", "terminal_novelty",
    "variance_grid", "write_figures", "write_latent_map", "write_run",
]
