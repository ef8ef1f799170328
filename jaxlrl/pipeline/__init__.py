"""The cGPLVM-RL pipeline (the paper's Figure 4): data → latent model → grid → tasks →
batched learners → best trace per task → poses Y* → FK.

This namespace holds what a user calls; the steps behind it are imported from their modules:

* :mod:`~jaxlrl.pipeline.config` — :class:`PlanConfig` (one schema, also ``config.json``'s),
  :func:`~jaxlrl.pipeline.config.plan_config` (options, task file and defaults, once), the
  defaults, the paper's tasks;
* :mod:`~jaxlrl.pipeline.taskfile` — task files (TOML/JSON) → :class:`jaxlrl.rl.Task`;
* :mod:`~jaxlrl.pipeline.fitting` — the dataset and the latent-model fit;
* :mod:`~jaxlrl.pipeline.space` — the planning state space (latent grid + FK);
* :mod:`~jaxlrl.pipeline.plan` — tasks → MDP → learners → outcomes;
* :mod:`~jaxlrl.pipeline.targets` — sampled targets the plan's move graph reaches;
* :mod:`~jaxlrl.pipeline.metrics` — the data's FK once per run, novelty, joint steps, path
  return, smoothness;
* :mod:`~jaxlrl.pipeline.rundir` — :class:`RunDir`, the one owner of a run folder;
  :mod:`~jaxlrl.pipeline.policy` — its policy checkpoint; :mod:`~jaxlrl.pipeline.restore` —
  a finished run restored;
* :mod:`~jaxlrl.pipeline.punch` — punches at the capture's speed and their exports;
* :mod:`~jaxlrl.pipeline.present` — the text table and the many-task figure;
  :mod:`~jaxlrl.pipeline.figures` — a run's figures and animations;
* :mod:`~jaxlrl.pipeline.inspect` — motion data at a glance (``jaxlrl inspect``);
* :mod:`~jaxlrl.pipeline.runs` — whole runs (what the commands call).

Everything returned is arrays (numpy) so notebooks and experiment scripts can use the
results directly.
"""

from jaxlrl.pipeline.config import PlanConfig, demo_task_file, paper_task_file
from jaxlrl.pipeline.fitting import fit_latent, load_dataset
from jaxlrl.pipeline.plan import PlanResult, plan
from jaxlrl.pipeline.present import summary_table
from jaxlrl.pipeline.restore import load_run
from jaxlrl.pipeline.rundir import RunDir
from jaxlrl.pipeline.runs import demo_run, fit_run, plan_run, render_run, run
from jaxlrl.pipeline.space import build_grid
from jaxlrl.pipeline.targets import sample_tasks
from jaxlrl.pipeline.taskfile import TaskFile, load_task_file

__all__ = [
    "PlanConfig",
    "PlanResult",
    "RunDir",
    "TaskFile",
    "build_grid",
    "demo_run",
    "demo_task_file",
    "fit_latent",
    "fit_run",
    "load_dataset",
    "load_run",
    "load_task_file",
    "paper_task_file",
    "plan",
    "plan_run",
    "render_run",
    "run",
    "sample_tasks",
    "summary_table",
]
