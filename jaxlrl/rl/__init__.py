"""RL on the latent grid: grid MDP, tasks, SARSA(λ) / Watkins Q(λ), batched lockstep runs."""
from jaxlrl.rl.batch import BatchResult, BatchState, greedy_path, make_keys, run_batch
from jaxlrl.rl.grid import (ACTIONS, GridMDP, default_start, make_grid_mdp, mdp_from_latent_grid,
                            nearest_state)
from jaxlrl.rl.io import load_policy, save_policy
from jaxlrl.rl.learners import (DenseTrace, LearnerConfig, LearnerState, SparseTrace, draw_words,
                                egreedy, init_learner, learner_step)
from jaxlrl.rl.tasks import (Box, RewardConfig, Task, TaskArrays, check_start, compile_task,
                             make_task_arrays, stack_tasks)

__all__ = [
    "ACTIONS", "BatchResult", "BatchState", "Box", "DenseTrace", "GridMDP", "LearnerConfig",
    "LearnerState", "RewardConfig", "SparseTrace", "Task", "TaskArrays", "check_start",
    "compile_task", "default_start", "draw_words", "egreedy", "greedy_path", "init_learner",
    "learner_step", "load_policy", "make_grid_mdp", "make_keys", "make_task_arrays",
    "mdp_from_latent_grid", "nearest_state", "run_batch", "save_policy", "stack_tasks",
]
