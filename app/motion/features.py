"""The model's motion representation (continuous exponential maps of the driven joints) and its inverse.

``motion_features`` turns a BVH motion into (frames@20 FPS, 45) radians; ``features_to_motion`` turns such
features back into a full-skeleton Motion in the template's channel order, the undriven channels, root
position and offsets coming from the template (one frame of rest or mean values, the bundle's skeleton.bvh).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from app.errors import InvalidMotion
from app.motion.bvh import Motion
from app.motion.joints import FPS, UPPER_BODY_JOINTS, select_joints
from app.motion.resample import resample_count, resample_expmap
from app.motion.rotations import (
    continuous_expmap,
    euler_to_expmap,
    euler_to_quaternion,
    expmap_to_euler,
    quaternion_to_expmap,
)

__all__ = [
    "features_to_euler",
    "features_to_motion",
    "joint_euler",
    "motion_features",
    "resample_count",
    "resample_expmap",
    "skeleton_template",
]


def joint_euler(motion: Motion, joint: int) -> tuple[np.ndarray, str]:
    """(frames, 3) Euler degrees of one joint and their 3-letter order.

    Joints with fewer than three rotation channels get the missing axes appended with zero angles, which
    leaves their rotation unchanged; joints with none give zeros in "ZXY".
    """
    j = motion.skeleton.joints[joint]
    order = j.rotation_order
    columns = [motion.skeleton.channel_index(joint, f"{axis}rotation") for axis in order]
    angles = np.zeros((motion.n_frames, 3))
    angles[:, : len(order)] = motion.values[:, columns]
    full = order + "".join(a for a in "ZXY" if a not in order)
    return angles, full


def _joint_expmaps(motion: Motion, joints: Sequence[int]) -> np.ndarray:
    """(frames, J, 3) rotation vectors of the given joints' local rotations."""
    out = np.empty((motion.n_frames, len(joints), 3))
    for k, joint in enumerate(joints):
        angles, order = joint_euler(motion, joint)
        out[:, k] = euler_to_expmap(angles, order)
    return out


def motion_features(motion: Motion, joints: Sequence[str] = UPPER_BODY_JOINTS, fps: int = FPS) -> np.ndarray:
    """(frames at ``fps``, 3·len(joints)) continuous expmaps (radians) of ``joints``, resampled by slerp."""
    if motion.n_frames == 0:
        raise InvalidMotion("the motion has no frames ('Frames: 0')")
    indices = select_joints(motion.skeleton, joints)
    rotations = _joint_expmaps(motion, indices)
    if motion.fps != fps:
        rotations = resample_expmap(rotations, motion.fps, fps)
    return continuous_expmap(rotations).reshape(rotations.shape[0], -1)


def _check_features(features: np.ndarray, n_joints: int) -> np.ndarray:
    x = np.asarray(features, dtype=np.float64)
    if x.ndim != 2 or x.shape[1] != 3 * n_joints:
        raise InvalidMotion(f"features must have shape (frames, {3 * n_joints}), got {x.shape}")
    if not np.isfinite(x).all():
        raise InvalidMotion("features hold non-finite values (nan or inf)")
    return x.reshape(x.shape[0], n_joints, 3)


def features_to_euler(
    features: np.ndarray, template: Motion, joints: Sequence[str] = UPPER_BODY_JOINTS
) -> np.ndarray:
    """(frames, 3·J) Euler degrees, each joint in its own BVH channel order (as written to the BVH file).

    Angles are unwrapped over time (a 359° → -359° step becomes 359° → 361°), which keeps every rotation
    but stops players that interpolate channels from spinning the wrong way round.
    """
    indices = select_joints(template.skeleton, joints)
    rotations = _check_features(features, len(indices))
    by_order: dict[str, list[int]] = {}
    for k, joint in enumerate(indices):
        j = template.skeleton.joints[joint]
        if len(j.rotation_order) != 3:
            raise InvalidMotion(
                f"joint {j.name!r} of the template has rotation channels {j.rotation_order or 'none'}; "
                "a driven joint needs all three"
            )
        by_order.setdefault(j.rotation_order, []).append(k)
    out = np.empty_like(rotations)
    for order, ks in by_order.items():  # one conversion per rotation order, not per joint
        out[:, ks] = expmap_to_euler(rotations[:, ks], order)
    out = np.unwrap(out, period=360.0, axis=0)
    return out.reshape(out.shape[0], -1)


def features_to_motion(
    features: np.ndarray,
    template: Motion,
    joints: Sequence[str] = UPPER_BODY_JOINTS,
    fps: int = FPS,
    out_fps: float | None = None,
) -> Motion:
    """Inverse of ``motion_features``: a full-skeleton Motion at ``out_fps`` (default ``fps``).

    ``template`` supplies the skeleton, offsets, channel order, and the value of every channel the features
    do not drive (its first frame, repeated). Resampling happens on the expmaps (slerp) before conversion.
    """
    if template.n_frames < 1:
        raise InvalidMotion("the skeleton template has no frame of rest/mean values")
    indices = select_joints(template.skeleton, joints)
    x = np.asarray(features, dtype=np.float64)
    _check_features(x, len(indices))
    rate = float(out_fps or fps)
    if rate != fps:
        x = resample_expmap(x, fps, rate)
    euler = features_to_euler(x, template, joints).reshape(x.shape[0], len(indices), 3)
    values = np.repeat(template.values[:1], x.shape[0], axis=0)
    for k, joint in enumerate(indices):
        j = template.skeleton.joints[joint]
        columns = [template.skeleton.channel_index(joint, f"{axis}rotation") for axis in j.rotation_order]
        values[:, columns] = euler[:, k]
    return Motion(skeleton=template.skeleton, frame_time=1.0 / rate, values=values)


def skeleton_template(motions: Sequence[Motion]) -> Motion:
    """One frame of mean channel values over a corpus, on the first motion's skeleton and offsets.

    Position channels: arithmetic mean. Rotations: per joint, the chordal L2 mean rotation (the principal
    eigenvector of Σ q qᵀ over all frames, Markley et al. 2007), accumulated motion by motion so a
    corpus of hours fits in memory, then written back as Euler angles in the joint's channel order. Joints
    with only one or two rotation channels get the per-channel circular mean instead.
    """
    if not motions:
        raise InvalidMotion("cannot build a skeleton template from no motions")
    skeleton = motions[0].skeleton
    for m in motions[1:]:
        if not skeleton.same_layout(m.skeleton):
            raise InvalidMotion("the motions have different skeletons (joint names, parents or channels differ)")
    total = sum(m.n_frames for m in motions)
    if total == 0:
        raise InvalidMotion("cannot build a skeleton template: the motions have no frames")
    sums = np.zeros(skeleton.channel_count)  # position channels
    circular = np.zeros(skeleton.channel_count, dtype=np.complex128)  # partial-rotation channels
    scatter = np.zeros((len(skeleton.joints), 4, 4))  # Σ q qᵀ per joint
    for m in motions:
        sums += m.values.sum(axis=0)
        circular += np.exp(1j * np.radians(m.values)).sum(axis=0)
        for i, joint in enumerate(skeleton.joints):
            if len(joint.rotation_order) == 3 and m.n_frames:
                angles, order = joint_euler(m, i)
                q = euler_to_quaternion(angles, order).reshape(-1, 4)
                scatter[i] += q.T @ q
    mean = sums / total
    for i, joint in enumerate(skeleton.joints):
        columns = [skeleton.channel_index(i, f"{axis}rotation") for axis in joint.rotation_order]
        if len(columns) == 3:
            _, vectors = np.linalg.eigh(scatter[i])
            rotvec = quaternion_to_expmap(vectors[:, -1])  # eigenvector of the largest eigenvalue
            mean[columns] = expmap_to_euler(rotvec, joint.rotation_order)
        elif columns:
            mean[columns] = np.degrees(np.angle(circular[columns]))
    return Motion(skeleton=skeleton, frame_time=motions[0].frame_time, values=mean[None, :])

