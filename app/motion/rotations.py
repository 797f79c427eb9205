"""Rotation conversions between BVH Euler angles, exponential maps and quaternions (scipy Rotation).

Conventions, used everywhere in app.motion:
- Euler angles are degrees in a BVH channel order such as "ZXY", which BVH means intrinsically:
  R = Rz·Rx·Ry acting on column vectors. scipy spells that ``from_euler("ZXY", ...)`` (uppercase = intrinsic).
  Lowercase orders are taken to mean the same BVH order (we never use scipy's extrinsic form).
- An exponential map (expmap, rotation vector) is θ·n in radians.
- Quaternions are (w, x, y, z).
All functions are vectorised over any leading shape (frames, joints, ...).
"""

from __future__ import annotations

import warnings

import numpy as np
from scipy.spatial.transform import Rotation

from app.errors import InvalidMotion

TWO_PI = 2.0 * np.pi


def _order(order: str) -> str:
    axes = order.upper()
    if len(axes) != 3 or sorted(axes) != ["X", "Y", "Z"]:
        raise InvalidMotion(f"rotation order must be a permutation of XYZ such as 'ZXY', got {order!r}")
    return axes


def _last3(values: np.ndarray, what: str) -> np.ndarray:
    array = np.asarray(values, dtype=np.float64)
    if array.ndim == 0 or array.shape[-1] != 3:
        raise InvalidMotion(f"{what} must have shape (..., 3), got {array.shape}")
    return array


def euler_to_rotation(angles_deg: np.ndarray, order: str) -> Rotation:
    """A scipy Rotation stack of (..., 3) BVH Euler angles (degrees, intrinsic ``order``), flattened."""
    angles = _last3(angles_deg, "Euler angles")
    return Rotation.from_euler(_order(order), angles.reshape(-1, 3), degrees=True)


def euler_to_expmap(angles_deg: np.ndarray, order: str) -> np.ndarray:
    """(..., 3) Euler degrees in ``order`` -> (..., 3) rotation vector (radians), θ in [0, π]."""
    angles = _last3(angles_deg, "Euler angles")
    return euler_to_rotation(angles, order).as_rotvec().reshape(angles.shape)


def expmap_to_euler(expmap: np.ndarray, order: str) -> np.ndarray:
    """(..., 3) rotation vectors -> (..., 3) Euler degrees in ``order``; at gimbal lock the third angle is 0."""
    vectors = _last3(expmap, "exponential maps")
    with warnings.catch_warnings():
        # At gimbal lock scipy warns and sets the third angle to zero; the rotation is still exact.
        warnings.filterwarnings("ignore", message="Gimbal lock detected")
        angles = Rotation.from_rotvec(vectors.reshape(-1, 3)).as_euler(_order(order), degrees=True)
    return angles.reshape(vectors.shape)


def expmap_to_quaternion(expmap: np.ndarray) -> np.ndarray:
    """(..., 3) rotation vectors -> (..., 4) unit quaternions (w, x, y, z) with w >= 0."""
    vectors = _last3(expmap, "exponential maps")
    xyzw = Rotation.from_rotvec(vectors.reshape(-1, 3)).as_quat(canonical=True)
    return np.concatenate([xyzw[:, 3:], xyzw[:, :3]], axis=1).reshape(vectors.shape[:-1] + (4,))


def quaternion_to_expmap(quaternions: np.ndarray) -> np.ndarray:
    """(..., 4) quaternions (w, x, y, z), any norm > 0 -> (..., 3) rotation vectors with θ in [0, π]."""
    q = np.asarray(quaternions, dtype=np.float64)
    if q.ndim == 0 or q.shape[-1] != 4:
        raise InvalidMotion(f"quaternions must have shape (..., 4), got {q.shape}")
    flat = q.reshape(-1, 4)
    return Rotation.from_quat(np.concatenate([flat[:, 1:], flat[:, :1]], axis=1)).as_rotvec().reshape(q.shape[:-1] + (3,))


def expmap_to_matrix(expmap: np.ndarray) -> np.ndarray:
    """(..., 3) rotation vectors -> (..., 3, 3) rotation matrices."""
    vectors = _last3(expmap, "exponential maps")
    return Rotation.from_rotvec(vectors.reshape(-1, 3)).as_matrix().reshape(vectors.shape + (3,))


def euler_to_matrix(angles_deg: np.ndarray, order: str) -> np.ndarray:
    """(..., 3) BVH Euler degrees -> (..., 3, 3) rotation matrices."""
    angles = _last3(angles_deg, "Euler angles")
    return euler_to_rotation(angles, order).as_matrix().reshape(angles.shape + (3,))


def continuous_expmap(expmap: np.ndarray) -> np.ndarray:
    """Make a (frames, ..., 3) expmap sequence continuous in time without changing any rotation.

    Each frame's θ·n is replaced by the 2π-equivalent (θ + 2πk)·n nearest the previous frame's (already
    adjusted) vector, so a rotation whose angle crosses π does not jump from π·n to -π·n. The first frame is
    kept as given. Vectorised: a fast pass aligns axis signs and unwraps the signed angle; frames where that
    is not the nearest choice (axes turning fast at large angles) are fixed by an exact frame-by-frame pass.
    """
    vectors = _last3(expmap, "exponential maps")
    if vectors.ndim < 2 or vectors.shape[0] < 2:
        return vectors.copy()
    shape = vectors.shape
    flat = vectors.reshape(shape[0], -1, 3)  # (frames, rotations, 3)
    theta = np.linalg.norm(flat, axis=-1)  # (frames, rotations)
    small = theta < 1e-12
    axis = np.where(small[..., None], 0.0, flat / np.where(small, 1.0, theta)[..., None])
    # Identity has no axis: borrow the previous frame's so the sign alignment below is not broken by it.
    for t in range(1, shape[0]) if small[1:].any() else range(0):
        axis[t, small[t]] = axis[t - 1, small[t]]
    # Fast pass: flip axes to agree in sign with the previous frame (cumulatively), then unwrap the angle.
    agree = np.sign(np.einsum("trc,trc->tr", axis[1:], axis[:-1]))
    agree[agree == 0] = 1.0
    sign = np.concatenate([np.ones((1, flat.shape[1])), np.cumprod(agree, axis=0)])
    signed = np.unwrap(sign * theta, axis=0)
    out = (signed * sign)[..., None] * axis
    out[0] = flat[0]
    # Check the nearest-to-previous rule on every frame at once; repair from the first frame that breaks it.
    bad = _violations(out, axis, theta)
    if bad.size:
        out = _sequential(out, axis, theta, int(bad[0]))
    return out.reshape(shape)


def _nearest_k(previous: np.ndarray, axis: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """Integer k making (θ + 2πk)·n nearest ``previous`` (least squares along the axis)."""
    return np.rint((np.einsum("...c,...c->...", previous, axis) - theta) / TWO_PI)


def _violations(out: np.ndarray, axis: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """Frames (>= 1) whose vector is not the nearest 2π-equivalent to the frame before it."""
    current = np.einsum("trc,trc->tr", out[1:], axis[1:])  # current θ + 2πk along n
    best = theta[1:] + TWO_PI * _nearest_k(out[:-1], axis[1:], theta[1:])
    wrong = np.abs(current - best) > 1e-6
    return np.nonzero(wrong.any(axis=1))[0] + 1


def _sequential(out: np.ndarray, axis: np.ndarray, theta: np.ndarray, start: int) -> np.ndarray:
    """Exact frame-by-frame rule from ``start`` on (rare: only when the fast pass was not the nearest)."""
    for t in range(start, out.shape[0]):
        k = _nearest_k(out[t - 1], axis[t], theta[t])
        out[t] = (theta[t] + TWO_PI * k)[:, None] * axis[t]
    return out
