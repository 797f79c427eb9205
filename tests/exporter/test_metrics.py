"""The paper's metrics on positions whose derivatives are known in closed form."""

from __future__ import annotations

import numpy as np
import pytest

from exporter.metrics import acceleration, hands_apart, jerk, rmse, summarise


def _trajectory(coefficients: tuple[float, ...], fps: float, frames: int = 50) -> np.ndarray:
    """(frames, 2 joints, 3) positions moving along x as a polynomial in time (cm)."""
    t = np.arange(frames) / fps
    x = sum(c * t**k for k, c in enumerate(coefficients))
    positions = np.zeros((frames, 2, 3))
    positions[:, :, 0] = x[:, None]
    return positions


def test_acceleration_of_uniform_acceleration_is_exact() -> None:
    positions = _trajectory((1.0, 2.0, 0.5 * 30.0), fps=20)  # x = 1 + 2t + 15t² → a = 30 cm/s²
    assert acceleration(positions, 20) == pytest.approx(30.0)
    assert jerk(positions, 20) == pytest.approx(0.0, abs=1e-6)


def test_jerk_of_cubic_motion_is_exact() -> None:
    positions = _trajectory((0.0, 0.0, 0.0, 7.0), fps=20)  # x = 7t³ → jerk = 42 cm/s³
    assert jerk(positions, 20) == pytest.approx(42.0)


def test_metrics_of_a_still_pose_are_zero() -> None:
    still = np.ones((10, 15, 3))
    assert acceleration(still, 20) == 0.0 and jerk(still, 20) == 0.0 and rmse(still, still) == 0.0


def test_rmse_is_root_mean_squared_joint_distance() -> None:
    a = np.zeros((4, 2, 3))
    b = a.copy()
    b[..., 0] = 3.0
    b[..., 1] = 4.0  # every joint 5 cm away
    assert rmse(a, b) == pytest.approx(5.0)
    with pytest.raises(ValueError, match="shapes differ"):
        rmse(a, b[:2])


def test_derivatives_need_enough_frames() -> None:
    with pytest.raises(ValueError, match="more than 3 frames"):
        jerk(np.zeros((3, 1, 3)), 20)


def test_summarise_gives_mean_and_std() -> None:
    assert summarise([1.0, 3.0]) == {"mean": 2.0, "std": 1.0}


def test_hands_apart_is_the_farther_hand_per_frame() -> None:
    joints = ("Spine", "LeftHand", "RightHand")
    a = np.zeros((4, 3, 3))
    b = a.copy()
    b[:, 0, 0] = 50.0  # the spine moves: not what shows two seeds apart
    b[:2, 1, 1] = 3.0  # left hand 3 cm off in the first two frames
    b[:, 2, 2] = 4.0  # right hand 4 cm off throughout
    assert hands_apart(a, b, joints) == pytest.approx(4.0)
    b[0, 1, 1] = 10.0
    assert hands_apart(a, b, joints) == pytest.approx((10 + 4 + 4 + 4) / 4)
    assert hands_apart(a, b, ("A", "B", "C")) == pytest.approx(50.0)  # no hands named: every joint counts
