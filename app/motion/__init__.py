"""Motion data: BVH, rotations, the model's joint features, kinematics (no FastAPI, no torch)."""

from app.motion.bvh import Joint, Motion, Skeleton, parse_bvh, read_bvh, write_bvh
from app.motion.features import features_to_euler, features_to_motion, motion_features, skeleton_template
from app.motion.joints import FPS, UPPER_BODY_JOINTS, select_joints
from app.motion.kinematics import feature_positions, joint_positions
from app.motion.resample import resample_count, resample_expmap

__all__ = [
    "FPS",
    "UPPER_BODY_JOINTS",
    "Joint",
    "Motion",
    "Skeleton",
    "feature_positions",
    "features_to_euler",
    "features_to_motion",
    "joint_positions",
    "motion_features",
    "parse_bvh",
    "read_bvh",
    "resample_count",
    "resample_expmap",
    "select_joints",
    "skeleton_template",
    "write_bvh",
]
