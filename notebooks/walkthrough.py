# ---
# jupyter:
#   jupytext:
#     formats: ipynb,py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # jaxlrl walkthrough: motion → GPDM latent space → batched SARSA(λ) → a planned punch
#
# This notebook runs the cGPLVM-RL pipeline of "Reinforcement Learning in Latent Space" on
# the embedded punching dataset: fit a GPDM, look at its latent map and variance, plan the
# paper's four punching tasks with many SARSA(λ) learners in one batched call, and animate
# the best punch. CI executes it in a small mode (`JAXLRL_NOTEBOOK_SMALL=1`: fewer
# sequences, a coarser grid, fewer seeds and episodes).

# %%
import os

import jax

jax.config.update("jax_enable_x64", True)  # GP code is float64 (entry points enable it)

import matplotlib.pyplot as plt
import numpy as np

from jaxlrl import latent
from jaxlrl import pipeline as P
from jaxlrl.pipeline.config import (
    DEFAULT_GRID_SHAPE,
    DEFAULT_MAX_MOVE_STEP,
    DEMO_FIT_ITERS,
    PAPER_READING_NOTE,
)
from jaxlrl.pipeline.figures import task_boxes
from jaxlrl.viz import latent as vlat
from jaxlrl.viz import motion as vmot
from jaxlrl.viz import rl as vrl

SMALL = os.environ.get("JAXLRL_NOTEBOOK_SMALL") == "1"
cfg = P.PlanConfig(
    data_variations=3 if SMALL else 10,
    fit_iters=10 if SMALL else DEMO_FIT_ITERS,
    grid_shape=(20, 16) if SMALL else DEFAULT_GRID_SHAPE,
    # small mode's 20 x 16 grid on a 10-iteration fit has moves of many frame steps
    max_move_step=None if SMALL else DEFAULT_MAX_MOVE_STEP,
    seeds=4 if SMALL else 32,
    learner={"episodes": 40} if SMALL else {},
)
print(cfg)

# %% [markdown]
# ## 1. Data: the embedded punching set
# Three patterns (high, middle, low with a crouch) × variations, 62 channels of a CMU-style
# skeleton, in the body frame (root on the ground-plane origin, facing +z).

# %%
ds = P.load_dataset(cfg)
print(ds.Y.shape, "frames × channels;", ds.n_sequences, "sequences at", ds.fps, "fps")
fig, axes = plt.subplots(3, 1, figsize=(14, 8))
for ax, pattern in zip(axes, ("high", "middle", "low")):
    i = next(i for i, lab in enumerate(ds.labels) if lab["pattern"] == pattern)
    vmot.plot_stick_figures(ds.skeleton, ds.sequences()[i], n=8, ax=ax, title=f"{pattern} punch")
plt.show()

# %% [markdown]
# ## 2. Fit a balanced GPDM (jit + optax L-BFGS) and lay the 2-D grid over it

# %%
model, info = P.fit_latent(ds, cfg)
print(f"objective {info.objective:.1f} after {info.n_iters} iterations ({info.message})")
grid = P.build_grid(model, ds, cfg)
x = np.asarray(model.x)
mean, _ = latent.predict(model, x)
metrics = latent.continuity_metrics(ds.Y, x, ds.seq_starts, k=5, Y_rec=np.asarray(mean))
print({k: round(float(v), 3) for k, v in metrics.items()})
gx, gy = (np.asarray(a) for a in grid.axes)
fig = vlat.plot_latent_map(
    x,
    ds.seq_starts,
    groups=vlat.pattern_groups(ds),
    var_grid=(gx, gy, np.asarray(grid.variance)),
    title="GPDM latent space: trajectories over log variance",
)
plt.show()

# %% [markdown]
# ## 3. Plan the paper's four tasks (targets and obstacle in the body frame)
# The paper's boxes as written, read as inches from the pelvis (y up, +z forward), no offset;
# all tasks × seeds learners run in lockstep inside one jit, and value iteration gives each
# task's exact optimum beside the learners' result.

# %%
print(PAPER_READING_NOTE)
task_file = P.demo_task_file(seeds=cfg.seeds)
result = P.plan(model, ds, grid, task_file, cfg)
summary = result.summary()
print(P.summary_table(summary))

# %%
fig, axes = plt.subplots(1, len(result.tasks), figsize=(5 * len(result.tasks), 4))
for ax, spec, o, ta in zip(axes, result.tasks, result.outcomes, result.compiled):
    vrl.plot_greedy_path(
        gx,
        gy,
        np.asarray(grid.variance),
        o.path,
        target=np.asarray(ta.target),
        obstacle=np.asarray(ta.obstacle),
        ax=ax,
        title=f"task {spec.name}",
    )
plt.show()
b = result.batch
vrl.plot_learning_curves(
    b.steps, b.returns, groups=b.task_index, labels=[s.name for s in result.tasks]
)
plt.show()

# %% [markdown]
# ## 4. The best punch of task (a), with its target (green) and obstacle (red)

# %%
o = result.outcomes[0]
spec = result.tasks[0]
vmot.plot_stick_figures(
    ds.skeleton,
    o.poses,
    n=min(8, len(o.poses)),
    boxes=task_boxes(spec),
    title=f"task {spec.name}: {len(o.path) - 1} moves, terminal pose new: {o.terminal_is_new}",
)
plt.show()
