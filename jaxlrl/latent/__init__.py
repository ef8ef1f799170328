"""Latent spaces of motion: GPLVM, GPDM (balanced, multi-sequence) and back-constrained
GPLVM, fitted with jit + optax; predictions, latent grids, metrics and checkpoints."""
from jaxlrl.latent.backconstraint import bc_kernel, bc_objective
from jaxlrl.latent.fit import FitConfig, FitInfo, fit, make_fit, prepare, validate_inputs
from jaxlrl.latent.gpdm import dynamics_indices, gpdm_objective
from jaxlrl.latent.gplvm import GPParams, gplvm_objective, pca
from jaxlrl.latent.io import load_model, save_model
from jaxlrl.latent.kernels import dyn_kernel, gp_nll, rbf_y
from jaxlrl.latent.metrics import continuity_metrics, jump_ratios, trustworthiness
from jaxlrl.latent.model import MODELS, FitData, LatentArrays, LatentModel, ModelSpec, objective
from jaxlrl.latent.predict import (dynamics_predict, grid_points, predict, predict_std, project,
                                   rollout)

__all__ = [
    "FitConfig", "FitInfo", "fit", "make_fit", "prepare", "validate_inputs",
    "LatentModel", "LatentArrays", "ModelSpec", "FitData", "MODELS", "GPParams", "objective",
    "gplvm_objective", "gpdm_objective", "bc_objective", "gp_nll", "rbf_y", "dyn_kernel",
    "bc_kernel", "dynamics_indices", "pca",
    "predict", "predict_std", "project", "dynamics_predict", "rollout", "grid_points",
    "continuity_metrics", "jump_ratios", "trustworthiness",
    "save_model", "load_model",
]
