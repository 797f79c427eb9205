"""Frame-rate conversion: the frame count rule, slerp, and 60 → 20 → 60 of smooth motion."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from app.motion.resample import (
    resample_count,
    resample_expmap,
    resample_linear,
    resample_quaternions,
    slerp_quaternions,
)
from app.motion.rotations import expmap_to_matrix, expmap_to_quaternion


@pytest.mark.parametrize(
    ("n_in", "src", "dst", "n_out"),
    [
        (1, 60, 20, 1),
        (3, 60, 20, 1),
        (4, 60, 20, 2),
        (7, 60, 20, 3),
        (216000, 60, 20, 72000),
        (10, 20, 60, 28),
        (10, 20, 30, 14),
        (0, 60, 20, 0),
        (5, 20, 20, 5),
        (11, 25, 10, 5),
    ],
)
def test_resample_count_rule(n_in: int, src: float, dst: float, n_out: int) -> None:
    assert resample_count(n_in, src, dst) == n_out


def test_resample_quaternions_60_to_20_keeps_every_third_frame() -> None:
    q = expmap_to_quaternion(Rotation.random(13, random_state=0).as_rotvec())
    out = resample_quaternions(q, 60, 20)
    assert out.shape == (5, 4)
    np.testing.assert_allclose(np.abs(np.sum(out * q[::3], axis=-1)), 1.0, atol=1e-12)


def test_slerp_midpoint_is_half_the_angle_and_takes_the_short_way() -> None:
    q0 = np.array([1.0, 0.0, 0.0, 0.0])
    q1 = -expmap_to_quaternion(np.array([0.0, 0.0, 1.0]))  # same rotation as +q, opposite sign
    mid = slerp_quaternions(q0, q1, np.array(0.5))
    np.testing.assert_allclose(np.abs(mid), [np.cos(0.25), 0, 0, np.sin(0.25)], atol=1e-12)


def test_resample_expmap_60_20_60_of_smooth_motion_is_close() -> None:
    t = np.arange(601) / 60.0  # 10 s at 60 FPS
    rotvec = np.stack([0.8 * np.sin(2 * np.pi * 0.3 * t), 0.5 * np.cos(2 * np.pi * 0.2 * t), 0.3 + 0 * t], axis=1)
    features = np.concatenate([rotvec, 0.5 * rotvec[:, ::-1]], axis=1)  # (601, 6) two joints
    low = resample_expmap(features, 60, 20)
    assert low.shape == (201, 6)
    back = resample_expmap(low, 20, 60)
    assert back.shape == (601, 6)
    error = Rotation.from_matrix(expmap_to_matrix(back.reshape(-1, 3))) * Rotation.from_matrix(
        expmap_to_matrix(features.reshape(-1, 3))
    ).inv()
    assert error.magnitude().max() < 2e-3  # radians


def test_resample_expmap_accepts_joint_axis_and_arbitrary_rates() -> None:
    x = np.zeros((25, 2, 3))
    x[:, 0, 2] = np.linspace(0, 1, 25)
    out = resample_expmap(x, 25, 10)
    assert out.shape == (10, 2, 3)
    # Output frame k is at source frame 2.5·k; the angle about a fixed axis interpolates linearly.
    np.testing.assert_allclose(out[:, 0, 2], np.arange(10) * 2.5 / 24, atol=1e-9)


def test_resample_linear_interpolates_positions() -> None:
    out = resample_linear(np.array([[0.0], [3.0], [6.0]]), 20, 60)
    np.testing.assert_allclose(out[:, 0], np.arange(7.0))
