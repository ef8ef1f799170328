"""Motion data: ASF/AMC/BVH, JAX forward kinematics, punch segmentation, data sources,
datasets and exports."""

from jaxlrl.motion.amc import load_amc, parse_amc, save_amc
from jaxlrl.motion.asf import load_asf, parse_asf
from jaxlrl.motion.bvh import BvhSkeleton, BvhTake, load_bvh, load_bvh_rig, parse_bvh, save_bvh
from jaxlrl.motion.dataset import Dataset
from jaxlrl.motion.export import export_poses
from jaxlrl.motion.fk import (
    FKTables,
    fk,
    fk_numpy,
    fk_tables,
    fk_with_rotations,
    local_rotations,
    rest_positions,
)
from jaxlrl.motion.ik import solve_ik
from jaxlrl.motion.rig import (
    EFFECTORS,
    arm_chain,
    arm_indices,
    effector_index,
    effector_joint,
    shoulder_joint,
    skeleton_from_bvh,
)
from jaxlrl.motion.root import (
    BodyFrame,
    from_body_frame,
    root_heading,
    to_body_frame,
    turn_heading,
    unwrap_root,
)
from jaxlrl.motion.segment import (
    Candidate,
    Punch,
    SegmentConfig,
    count_punches,
    punch_signals,
    punches_dataset,
    resample,
    segment_punches,
    segment_report,
)
from jaxlrl.motion.skeleton import (
    Bone,
    Skeleton,
    mirror_permutation,
    mirror_poses,
    skeleton_from_dict,
    skeleton_to_dict,
)
from jaxlrl.motion.source import (
    DataSource,
    Takes,
    load_bvh_punches,
    load_cmu_punches,
    load_dataset,
    load_takes,
)
from jaxlrl.motion.synth import default_skeleton, make_punching_dataset

__all__ = [
    "Bone",
    "Skeleton",
    "skeleton_to_dict",
    "skeleton_from_dict",
    "mirror_permutation",
    "mirror_poses",
    "load_asf",
    "parse_asf",
    "load_amc",
    "parse_amc",
    "save_amc",
    "BvhSkeleton",
    "save_bvh",
    "load_bvh",
    "parse_bvh",
    "fk",
    "fk_numpy",
    "fk_tables",
    "FKTables",
    "local_rotations",
    "fk_with_rotations",
    "rest_positions",
    "EFFECTORS",
    "arm_chain",
    "effector_index",
    "arm_indices",
    "BodyFrame",
    "to_body_frame",
    "from_body_frame",
    "root_heading",
    "unwrap_root",
    "turn_heading",
    "Punch",
    "SegmentConfig",
    "segment_punches",
    "count_punches",
    "punch_signals",
    "resample",
    "load_cmu_punches",
    "load_bvh_punches",
    "punches_dataset",
    "segment_report",
    "Candidate",
    "BvhTake",
    "load_bvh_rig",
    "skeleton_from_bvh",
    "effector_joint",
    "shoulder_joint",
    "Dataset",
    "DataSource",
    "Takes",
    "load_dataset",
    "load_takes",
    "export_poses",
    "default_skeleton",
    "make_punching_dataset",
    "solve_ik",
]
