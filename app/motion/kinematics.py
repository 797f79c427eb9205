"""Forward kinematics: 3D joint positions (file units, cm for GENEA) for metrics and JSON output.

BVH semantics: a joint's global rotation is parent_global · R_local (R_local from its Euler channels in
file order, intrinsic); its position is parent_position + parent_global · t_local, where t_local is the
OFFSET, except that position channels, when a joint has them, replace the offset on their axes (as three.js
BVHLoader and Blender do; exporters that write 6 channels on every joint put the offset there).
Positions are hip-centred by default: the root's translation is removed, its rotation kept.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from app.motion.bvh import Motion
from app.motion.features import features_to_motion, joint_euler
from app.motion.joints import UPPER_BODY_JOINTS, select_joints
from app.motion.rotations import euler_to_matrix


def local_translations(motion: Motion) -> np.ndarray:
    """(frames, n_joints, 3) local translation of each joint: its offset, overridden by position channels."""
    skeleton = motion.skeleton
    out = np.empty((motion.n_frames, len(skeleton.joints), 3))
    for i, joint in enumerate(skeleton.joints):
        out[:, i] = joint.offset
        for axis in joint.position_axes:
            out[:, i, "XYZ".index(axis)] = motion.values[:, skeleton.channel_index(i, f"{axis}position")]
    return out


def joint_positions(motion: Motion, *, hip_centred: bool = True) -> np.ndarray:
    """(frames, n_joints, 3) global joint positions; the root sits at the origin when ``hip_centred``."""
    skeleton = motion.skeleton
    translations = local_translations(motion)  # (frames, joints, 3)
    if hip_centred:
        for i, joint in enumerate(skeleton.joints):
            if joint.parent < 0:
                translations[:, i] = 0.0
    n_frames, n_joints = motion.n_frames, len(skeleton.joints)
    rotations = np.empty((n_frames, n_joints, 3, 3))  # global rotation matrices
    positions = np.empty((n_frames, n_joints, 3))
    for i, joint in enumerate(skeleton.joints):  # file order: parents before children
        angles, order = joint_euler(motion, i)
        local = euler_to_matrix(angles, order)  # (frames, 3, 3)
        if joint.parent < 0:
            rotations[:, i] = local
            positions[:, i] = translations[:, i]
        else:
            parent = rotations[:, joint.parent]
            rotations[:, i] = parent @ local
            positions[:, i] = positions[:, joint.parent] + np.einsum("fij,fj->fi", parent, translations[:, i])
    return positions


def feature_positions(
    features: np.ndarray, template: Motion, joints: Sequence[str] = UPPER_BODY_JOINTS
) -> np.ndarray:
    """(frames, len(joints), 3) hip-centred positions of the driven joints for features on ``template``.

    Undriven ancestors (the root's rotation, for one) keep the template's values, as in the BVH we write.
    """
    motion = features_to_motion(features, template, joints)
    return joint_positions(motion)[:, list(select_joints(template.skeleton, joints))]
