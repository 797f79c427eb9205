"""Forward kinematics in the file's units, hip-centred."""

from __future__ import annotations

import numpy as np

from app.motion.bvh import Joint, Motion, Skeleton
from app.motion.features import motion_features
from app.motion.joints import select_joints
from app.motion.kinematics import feature_positions, joint_positions


def _cumulative_offsets(skeleton: Skeleton) -> np.ndarray:
    out = np.zeros((len(skeleton.joints), 3))
    for i, joint in enumerate(skeleton.joints):
        if joint.parent >= 0:
            out[i] = out[joint.parent] + joint.offset
    return out


def test_joint_positions_rest_pose_is_cumulative_offsets(upper_body) -> None:
    skeleton = upper_body()
    values = np.zeros((2, skeleton.channel_count))
    values[:, :3] = [5.0, 90.0, -3.0]  # root translation is removed (hip-centred)
    positions = joint_positions(Motion(skeleton, 0.05, values))
    assert positions.shape == (2, 17, 3)
    np.testing.assert_allclose(positions[0], _cumulative_offsets(skeleton), atol=1e-12)
    absolute = joint_positions(Motion(skeleton, 0.05, values), hip_centred=False)
    np.testing.assert_allclose(absolute[1] - absolute[1, 0], positions[1], atol=1e-12)
    np.testing.assert_allclose(absolute[1, 0], [5.0, 90.0, -3.0])


def test_joint_positions_rest_pose_on_genea(genea_motion: Motion) -> None:
    rest = Motion(genea_motion.skeleton, 0.05, np.zeros((1, genea_motion.skeleton.channel_count)))
    np.testing.assert_allclose(joint_positions(rest)[0], _cumulative_offsets(rest.skeleton), atol=1e-9)
    head = genea_motion.skeleton.index("Head")
    assert 50 < np.linalg.norm(joint_positions(genea_motion)[:, head], axis=-1).mean() < 80  # cm above the hips


def test_joint_positions_rotation_moves_children_not_joint() -> None:
    # Root at origin, arm 10 cm along +X rotated 90° about Z by the parent: the child lands on +Y.
    skeleton = Skeleton(
        [
            Joint("Root", -1, np.zeros(3), ("Zrotation", "Xrotation", "Yrotation")),
            Joint("Arm", 0, np.array([10.0, 0.0, 0.0]), ("Xposition", "Yposition", "Zposition", "Zrotation")),
            Joint("Hand", 1, np.array([5.0, 0.0, 0.0]), ("Zrotation",)),
        ]
    )
    values = np.array([[90.0, 0.0, 0.0, 10.0, 0.0, 0.0, 90.0, 0.0]])  # Arm has 6-style position channels
    positions = joint_positions(Motion(skeleton, 0.05, values))[0]
    np.testing.assert_allclose(positions, [[0, 0, 0], [0, 10, 0], [-5, 10, 0]], atol=1e-12)


def test_feature_positions_match_full_fk(upper_body, make_smooth_motion) -> None:
    motion = make_smooth_motion(upper_body(), 20, 20)
    template = Motion(motion.skeleton, 0.05, motion.values[:1].copy())
    features = motion_features(motion)
    positions = feature_positions(features, template)
    assert positions.shape == (20, 15, 3)
    # The template fixes the root's rotation; with it equal to frame 0's, frame 0 must match exactly.
    full = joint_positions(motion)[:, list(select_joints(motion.skeleton))]
    np.testing.assert_allclose(positions[0], full[0], atol=1e-9)


def test_feature_positions_equal_fk_of_the_written_motion(upper_body, make_smooth_motion) -> None:
    """Straight from expmaps, every frame: the positions of the BVH we would write (template root turned)."""
    from app.motion.features import features_to_motion

    motion = make_smooth_motion(upper_body(), 30, 20)
    template = Motion(motion.skeleton, 0.05, motion.values[7:8].copy())  # a root rotation that is not identity
    features = np.random.default_rng(2).normal(0, 1.2, (30, 45))  # large angles, past π
    expected = joint_positions(features_to_motion(features, template))[:, list(select_joints(motion.skeleton))]
    np.testing.assert_allclose(feature_positions(features, template), expected, atol=1e-9)
