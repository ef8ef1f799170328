"""RL on the latent grid: grid MDP, tasks, SARSA(λ) / Watkins Q(λ), batched lockstep runs."""

from jaxlrl.rl.batch import RunFns, batch_layout, greedy_path, make_run, run_batch
from jaxlrl.rl.env import env_step
from jaxlrl.rl.grid import (
    ACTIONS,
    default_start,
    make_grid_mdp,
    mdp_from_latent_grid,
    nearest_state,
)
from jaxlrl.rl.hooks import chain_hooks, progress_bar
from jaxlrl.rl.io import load_policy, restore_run_state, run_checkpointer, save_policy
from jaxlrl.rl.learners import (
    LearnerConfig,
    draw_words,
    egreedy,
    init_learner,
    learner_step,
    make_keys,
    q_lambda_td,
    sarsa_td,
)
from jaxlrl.rl.tasks import (
    EFFECTOR_NAMES,
    Box,
    RewardConfig,
    Task,
    check_start,
    compile_task,
    make_task_arrays,
    stack_tasks,
    vec3,
)
from jaxlrl.rl.types import (
    BatchResult,
    BatchState,
    BlockEvent,
    DenseTrace,
    GridMDP,
    LearnerState,
    SparseTrace,
    TaskArrays,
)

__all__ = [
    "ACTIONS",
    "EFFECTOR_NAMES",
    "BatchResult",
    "BatchState",
    "BlockEvent",
    "Box",
    "DenseTrace",
    "GridMDP",
    "LearnerConfig",
    "LearnerState",
    "RewardConfig",
    "RunFns",
    "SparseTrace",
    "Task",
    "TaskArrays",
    "batch_layout",
    "chain_hooks",
    "check_start",
    "compile_task",
    "default_start",
    "draw_words",
    "egreedy",
    "env_step",
    "greedy_path",
    "init_learner",
    "learner_step",
    "load_policy",
    "make_grid_mdp",
    "make_keys",
    "make_run",
    "make_task_arrays",
    "mdp_from_latent_grid",
    "nearest_state",
    "progress_bar",
    "q_lambda_td",
    "restore_run_state",
    "run_batch",
    "run_checkpointer",
    "sarsa_td",
    "save_policy",
    "stack_tasks",
    "vec3",
]
