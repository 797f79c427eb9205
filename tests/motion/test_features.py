"""The 45-value expmap features and their explicit inverse onto a full skeleton."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from app.errors import InvalidMotion
from app.motion.bvh import Motion, read_bvh, write_bvh
from app.motion.features import (
    features_to_euler,
    features_to_motion,
    joint_euler,
    motion_features,
    skeleton_template,
)
from app.motion.joints import UPPER_BODY_JOINTS, select_joints
from app.motion.rotations import euler_to_matrix, expmap_to_matrix


def _template(motion: Motion) -> Motion:
    return Motion(motion.skeleton, motion.frame_time, motion.values[:1].copy())


def _angle_error(a: np.ndarray, b: np.ndarray) -> float:
    """Largest rotation angle (rad) between two stacks of rotation matrices."""
    ra = Rotation.from_matrix(a.reshape(-1, 3, 3))
    rb = Rotation.from_matrix(b.reshape(-1, 3, 3))
    return float((ra * rb.inv()).magnitude().max())


def test_motion_features_shape_rate_and_continuity(upper_body, make_smooth_motion) -> None:
    motion = make_smooth_motion(upper_body(), 601, 60, amplitude=100.0)  # 10 s at 60 FPS, large angles
    features = motion_features(motion)
    assert features.shape == (201, 45)
    assert np.linalg.norm(features.reshape(-1, 3), axis=1).max() > np.pi  # some joint's angle passes π ...
    assert np.abs(np.diff(features, axis=0)).max() < 1.0  # ... without a 2π jump
    # Frame k at 20 FPS is frame 3k at 60 FPS, rotation for rotation.
    spine = select_joints(motion.skeleton)[0]
    angles, order = joint_euler(motion, spine)
    assert _angle_error(expmap_to_matrix(features[:, :3]), euler_to_matrix(angles[::3], order)) < 1e-9


@pytest.mark.parametrize("order", ["ZXY", "XYZ", "YZX"])
def test_features_to_motion_inverts_motion_features(upper_body, make_smooth_motion, order: str) -> None:
    motion = make_smooth_motion(upper_body(order), 40, 20, seed=5, amplitude=170.0)
    features = motion_features(motion)
    rebuilt = features_to_motion(features, _template(motion))
    assert rebuilt.skeleton is motion.skeleton and rebuilt.frame_time == 0.05
    for joint in select_joints(motion.skeleton):
        a, o = joint_euler(rebuilt, joint)
        b, _ = joint_euler(motion, joint)
        assert _angle_error(euler_to_matrix(a, o), euler_to_matrix(b, o)) < 1e-9
    np.testing.assert_allclose(motion_features(rebuilt), features, atol=1e-9)


def test_features_inverse_property_seeded_random(upper_body) -> None:
    # inverse(transform(x)) ≈ x for random expmaps: features → motion → features, compared as rotations.
    template = Motion(upper_body(), 0.05, np.zeros((1, upper_body().channel_count)))
    for seed in range(5):
        x = Rotation.random(30 * 15, random_state=seed).as_rotvec().reshape(30, 45) * 0.999
        back = motion_features(features_to_motion(x, template))
        assert _angle_error(expmap_to_matrix(back.reshape(-1, 3)), expmap_to_matrix(x.reshape(-1, 3))) < 1e-9


def test_features_to_motion_keeps_undriven_channels_and_resamples(upper_body, make_smooth_motion) -> None:
    motion = make_smooth_motion(upper_body(), 10, 20)
    template = _template(motion)
    out = features_to_motion(motion_features(motion), template, out_fps=60)
    assert out.n_frames == 28 and out.frame_time == 1 / 60
    undriven = [0, 16]  # Hips (positions and rotation) and RightUpLeg are not in the features
    for joint in undriven:
        columns = motion.skeleton.channel_slice(joint)
        np.testing.assert_array_equal(out.values[:, columns], np.repeat(template.values[:, columns], 28, axis=0))
    again = read_bvh(write_bvh(out))
    assert again.n_frames == 28 and again.frame_time == out.frame_time


def test_features_to_euler_is_unwrapped_in_channel_order(upper_body) -> None:
    template = Motion(upper_body(), 0.05, np.zeros((1, upper_body().channel_count)))
    x = np.zeros((3, 45))
    x[:, 2] = [np.radians(170), np.radians(179.5), np.radians(190)]  # Spine about Z past 180°
    euler = features_to_euler(x, template)
    np.testing.assert_allclose(euler[:, 0], [170, 179.5, 190], atol=1e-9)  # ZXY: first value is Z


def test_features_to_motion_rejects_bad_shapes_and_values(upper_body) -> None:
    template = Motion(upper_body(), 0.05, np.zeros((1, upper_body().channel_count)))
    with pytest.raises(InvalidMotion, match=r"shape \(frames, 45\)"):
        features_to_motion(np.zeros((4, 44)), template)
    with pytest.raises(InvalidMotion, match="non-finite"):
        features_to_motion(np.full((4, 45), np.nan), template)


def test_skeleton_template_mean_rotation_and_positions(upper_body) -> None:
    skeleton = upper_body()
    values = np.zeros((4, skeleton.channel_count))
    values[:, 0] = [0.0, 2.0, 4.0, 6.0]  # Hips Xposition
    z = skeleton.channel_index(1, "Zrotation")  # Spine Z: ±179° average to 180°, not 0°
    values[:, z] = [179.0, -179.0, 178.0, -178.0]
    motions = [Motion(skeleton, 1 / 60, values[:2]), Motion(skeleton, 1 / 60, values[2:])]
    template = skeleton_template(motions)
    assert template.values.shape == (1, skeleton.channel_count) and template.frame_time == 1 / 60
    assert template.values[0, 0] == pytest.approx(3.0)
    assert abs(abs(template.values[0, z]) - 180.0) < 1e-6


def test_skeleton_template_refuses_mixed_skeletons(upper_body) -> None:
    a = Motion(upper_body("ZXY"), 0.05, np.zeros((1, 54)))
    b = Motion(upper_body("XYZ"), 0.05, np.zeros((1, 54)))
    with pytest.raises(InvalidMotion, match="different skeletons"):
        skeleton_template([a, b])


def test_genea_features_round_trip(genea_motion: Motion) -> None:
    features = motion_features(genea_motion)
    assert features.shape == (200, 45)
    template = skeleton_template([genea_motion])
    rebuilt = features_to_motion(features, template)
    assert rebuilt.skeleton.channel_count == genea_motion.skeleton.channel_count
    np.testing.assert_allclose(motion_features(rebuilt), features, atol=1e-9)
    assert [genea_motion.skeleton.joints[i].name for i in select_joints(rebuilt.skeleton)] == list(UPPER_BODY_JOINTS)


def test_motion_features_of_a_motion_without_frames_is_a_clear_error(upper_body) -> None:
    with pytest.raises(InvalidMotion, match="no frames"):
        motion_features(Motion(upper_body(), 0.05, np.zeros((0, 54))))
