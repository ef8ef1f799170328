"""A small corridor MDP shared by the learner tests (a helper module, not a test module).

A 7 × 5 grid whose confident states run along ``iy = ROW``; the target box sits at the
corridor's far end; ``OBST`` blocks one corridor cell.
"""

from __future__ import annotations

import numpy as np

from jaxlrl.rl import Box, RewardConfig, make_grid_mdp

NX, NY, ROW = 7, 5, 2  # corridor of confident states along iy = ROW


def corridor_mdp():
    ix, iy = np.meshgrid(np.arange(NX), np.arange(NY), indexing="ij")
    var = np.where(iy == ROW, 0.01, 0.01 + 0.5 * np.abs(iy - ROW)).reshape(-1)
    eff = np.stack([ix, iy, 0 * ix], -1).reshape(-1, 3).astype(float)
    return make_grid_mdp((NX, NY), var, eff)


def sid(ix, iy):
    return ix * NY + iy


TARGET = Box((NX - 1.5, ROW - 0.5, -1), (NX - 0.5, ROW + 0.5, 1))
RCFG = RewardConfig(variance_weight=3.0, target_reward=5.0, step_reward=-0.05)
OBST = Box((2.5, ROW - 0.5, -1), (3.5, ROW + 0.5, 1))
