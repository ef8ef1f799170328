"""Latent spaces of motion: GPLVM, GPDM (balanced, multi-sequence) and back-constrained
GPLVM, fitted with jit + optax; predictions, latent grids, metrics and checkpoints."""

from jaxlrl.latent.backconstraint import bc_kernel, bc_objective
from jaxlrl.latent.fit import (
    EXACT_MAX_FRAMES,
    SPARSE_DEFAULT,
    FitConfig,
    FitInfo,
    FitState,
    available_memory,
    check_memory,
    choose_sparse,
    fit,
    initial_state,
    make_fit,
    memory_needed,
    prepare,
    validate_inputs,
)
from jaxlrl.latent.gpdm import dynamics_indices, gpdm_objective
from jaxlrl.latent.gplvm import GPParams, gplvm_objective, pca
from jaxlrl.latent.hooks import chain, tqdm_progress
from jaxlrl.latent.io import fit_checkpointer, load_model, restore_fit_state, save_model
from jaxlrl.latent.kernels import DynParams, RBFParams, dyn_kernel, rbf_y
from jaxlrl.latent.likelihood import IMPLS, gp_nll, gp_nll_pair, host_impl, resolve_impl
from jaxlrl.latent.metrics import continuity_metrics, jump_ratios, trustworthiness
from jaxlrl.latent.model import (
    MODELS,
    SPARSE_MODELS,
    FitData,
    LatentArrays,
    LatentModel,
    ModelSpec,
    objective,
)
from jaxlrl.latent.predict import (
    dynamics_predict,
    grid_points,
    predict,
    predict_std,
    project,
    rollout,
)
from jaxlrl.latent.sparse import (
    SparseParams,
    sparse_gpdm_objective,
    sparse_gplvm_objective,
    vfe_nll,
)

__all__ = [
    "FitConfig",
    "FitInfo",
    "FitState",
    "fit",
    "make_fit",
    "initial_state",
    "prepare",
    "validate_inputs",
    "choose_sparse",
    "check_memory",
    "memory_needed",
    "available_memory",
    "EXACT_MAX_FRAMES",
    "SPARSE_DEFAULT",
    "SPARSE_MODELS",
    "SparseParams",
    "sparse_gpdm_objective",
    "sparse_gplvm_objective",
    "vfe_nll",
    "LatentModel",
    "LatentArrays",
    "ModelSpec",
    "FitData",
    "MODELS",
    "GPParams",
    "RBFParams",
    "DynParams",
    "objective",
    "gplvm_objective",
    "gpdm_objective",
    "bc_objective",
    "gp_nll",
    "gp_nll_pair",
    "IMPLS",
    "resolve_impl",
    "host_impl",
    "rbf_y",
    "dyn_kernel",
    "bc_kernel",
    "dynamics_indices",
    "pca",
    "predict",
    "predict_std",
    "project",
    "dynamics_predict",
    "rollout",
    "grid_points",
    "continuity_metrics",
    "jump_ratios",
    "trustworthiness",
    "save_model",
    "load_model",
    "fit_checkpointer",
    "restore_fit_state",
    "tqdm_progress",
    "chain",
]
