"""Euler ↔ expmap ↔ quaternion conversions and expmap continuity."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from app.errors import InvalidMotion
from app.motion.rotations import (
    continuous_expmap,
    euler_to_expmap,
    euler_to_matrix,
    euler_to_quaternion,
    expmap_to_euler,
    expmap_to_matrix,
    expmap_to_quaternion,
    quaternion_to_expmap,
)

ORDERS = ["XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX"]


def _elementary(axis: str, deg: float) -> np.ndarray:
    return Rotation.from_euler(axis.lower(), deg, degrees=True).as_matrix()


def test_euler_to_matrix_is_bvh_intrinsic_product() -> None:
    # BVH "ZXY" means R = Rz · Rx · Ry (column vectors), the order the channels are listed in.
    z, x, y = 30.0, -50.0, 70.0
    expected = _elementary("z", z) @ _elementary("x", x) @ _elementary("y", y)
    np.testing.assert_allclose(euler_to_matrix(np.array([z, x, y]), "ZXY"), expected, atol=1e-12)


@pytest.mark.parametrize("order", ORDERS)
def test_euler_expmap_euler_round_trip_every_order(order: str) -> None:
    rng = np.random.default_rng(0)
    angles = rng.uniform(-180, 180, (50, 4, 3))
    middle = 1  # the middle angle of a Tait-Bryan order lives in [-90, 90]; lock it at ±90 for some frames
    angles[:10, :, middle] = 90.0
    angles[10:20, :, middle] = -90.0
    angles[20:25, :, middle] = 89.9999
    expmap = euler_to_expmap(angles, order)
    assert expmap.shape == angles.shape
    assert np.linalg.norm(expmap, axis=-1).max() <= np.pi + 1e-9
    back = expmap_to_euler(expmap, order)
    np.testing.assert_allclose(euler_to_matrix(back, order), euler_to_matrix(angles, order), atol=1e-9)


def test_expmap_to_quaternion_is_wxyz_and_inverts() -> None:
    rotvec = np.array([[0.0, 0.0, np.pi / 2], [0.3, -0.2, 0.1]])
    q = expmap_to_quaternion(rotvec)
    np.testing.assert_allclose(q[0], [np.cos(np.pi / 4), 0, 0, np.sin(np.pi / 4)], atol=1e-12)
    assert (q[:, 0] >= 0).all()
    np.testing.assert_allclose(quaternion_to_expmap(q), rotvec, atol=1e-12)
    np.testing.assert_allclose(expmap_to_matrix(rotvec[0]), _elementary("z", 90), atol=1e-12)


def test_rotations_reject_bad_orders_and_shapes() -> None:
    with pytest.raises(InvalidMotion, match="permutation of XYZ"):
        euler_to_expmap(np.zeros(3), "ZXZ")
    with pytest.raises(InvalidMotion, match=r"shape \(\.\.\., 3\)"):
        expmap_to_euler(np.zeros((2, 4)), "XYZ")


def test_continuous_expmap_crossing_pi_has_no_jump() -> None:
    # A rotation about a slowly tilting axis whose angle grows from 2.8 to 3.5 rad, through π.
    t = np.linspace(0, 1, 60)
    theta = 2.8 + 0.7 * t
    axis = np.stack([np.sin(0.2 * t), np.zeros_like(t), np.cos(0.2 * t)], axis=1)
    canonical = Rotation.from_rotvec(theta[:, None] * axis).as_rotvec()[:, None, :]  # (frames, 1, 3)
    assert np.linalg.norm(np.diff(canonical, axis=0), axis=-1).max() > 5  # the jump we must remove
    smooth = continuous_expmap(canonical)
    assert np.linalg.norm(np.diff(smooth, axis=0), axis=-1).max() < 0.05
    np.testing.assert_allclose(smooth[:, 0], theta[:, None] * axis, atol=1e-9)
    np.testing.assert_allclose(expmap_to_matrix(smooth), expmap_to_matrix(canonical), atol=1e-9)


def test_continuous_expmap_keeps_rotations_and_picks_nearest_equivalent() -> None:
    rng = np.random.default_rng(3)
    noisy = Rotation.random(400, random_state=4).as_rotvec().reshape(100, 4, 3)  # big random steps
    smooth = continuous_expmap(noisy)
    np.testing.assert_allclose(expmap_to_matrix(smooth), expmap_to_matrix(noisy), atol=1e-9)
    np.testing.assert_array_equal(smooth[0], noisy[0])
    for t in rng.integers(1, 100, 20):  # each frame: no other (θ + 2πk)·n is nearer the previous frame
        for j in range(4):
            theta = np.linalg.norm(noisy[t, j])
            n = noisy[t, j] / theta
            candidates = (theta + 2 * np.pi * np.arange(-3, 4))[:, None] * n
            best = candidates[np.argmin(np.linalg.norm(candidates - smooth[t - 1, j], axis=1))]
            np.testing.assert_allclose(smooth[t, j], best, atol=1e-9)


def test_continuous_expmap_through_identity_and_short_input() -> None:
    x = np.array([[0.0, 0.0, 3.0], [0.0, 0.0, 0.0], [0.0, 0.0, -3.1]])  # passes through the identity
    out = continuous_expmap(x)
    np.testing.assert_allclose(expmap_to_matrix(out), expmap_to_matrix(x), atol=1e-12)
    assert out.shape == (3, 3)
    np.testing.assert_array_equal(continuous_expmap(x[:1]), x[:1])


def _same_quaternions(ours: np.ndarray, reference_xyzw: np.ndarray) -> None:
    """Equal up to the sign that every rotation's two quaternions differ by."""
    theirs = np.roll(reference_xyzw, 1, axis=-1)  # x y z w -> w x y z
    dots = np.abs(np.sum(ours * theirs, axis=-1))
    np.testing.assert_allclose(dots, 1.0, atol=1e-12)


@pytest.mark.parametrize("order", ORDERS)
def test_every_conversion_matches_scipy(order: str) -> None:
    rng = np.random.default_rng(11)
    angles = rng.uniform(-180, 180, (300, 3))
    angles[:20, 1] = 90.0  # gimbal lock, both signs, and just off it
    angles[20:40, 1] = -90.0
    angles[40:50, 1] = 90.0 - 1e-6  # within GIMBAL_LOCK too: scipy's own angles are compared from row 50 on
    reference = Rotation.from_euler(order, angles, degrees=True)
    _same_quaternions(euler_to_quaternion(angles, order), reference.as_quat())
    np.testing.assert_allclose(euler_to_matrix(angles, order), reference.as_matrix(), atol=1e-12)
    np.testing.assert_allclose(euler_to_expmap(angles, order), reference.as_rotvec(), atol=1e-9)
    # Back to Euler: scipy's angles wherever they are unique (off the lock); the same rotation everywhere.
    expmap = reference.as_rotvec()
    back = expmap_to_euler(expmap, order)
    np.testing.assert_allclose(euler_to_matrix(back, order), reference.as_matrix(), atol=1e-7)
    assert np.abs(back[:, 1]).max() <= 90.0 + 1e-9
    np.testing.assert_allclose(back[50:], reference[50:].as_euler(order, degrees=True), atol=1e-7)
    np.testing.assert_array_equal(back[:40, 2], 0.0)  # at the lock the third angle is 0, as scipy sets it


def test_rotation_vectors_match_scipy_at_small_and_half_turn_angles() -> None:
    rng = np.random.default_rng(12)
    axes = rng.normal(size=(8, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    theta = np.array([0.0, 1e-12, 1e-7, 9.99e-4, 1.001e-3, 1.0, np.pi - 1e-9, np.pi])
    rotvec = theta[:, None] * axes
    reference = Rotation.from_rotvec(rotvec)
    q = expmap_to_quaternion(rotvec)
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-15)
    _same_quaternions(q, reference.as_quat())
    np.testing.assert_allclose(expmap_to_matrix(rotvec), reference.as_matrix(), atol=1e-15)
    np.testing.assert_allclose(quaternion_to_expmap(q[:-1]), rotvec[:-1], rtol=1e-12, atol=1e-15)
    # A half turn's vector is ±π·n: either is the same rotation.
    np.testing.assert_allclose(np.abs(quaternion_to_expmap(q[-1])), np.abs(rotvec[-1]), atol=1e-12)
    scaled = 3.5 * np.roll(reference.as_quat(), 1, axis=-1)  # any norm above zero
    np.testing.assert_allclose(expmap_to_matrix(quaternion_to_expmap(scaled)), reference.as_matrix(), atol=1e-12)
    with pytest.raises(InvalidMotion, match="norm above zero"):
        quaternion_to_expmap(np.zeros((2, 4)))
    with pytest.raises(InvalidMotion, match="finite"):
        quaternion_to_expmap(np.array([np.nan, 0.0, 0.0, 1.0]))
