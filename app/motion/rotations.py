"""Rotation conversions between BVH Euler angles, exponential maps, quaternions and matrices, in numpy.

Conventions, used everywhere in app.motion:
- Euler angles are degrees in a BVH channel order such as "ZXY", which BVH means intrinsically:
  R = Rz·Rx·Ry acting on column vectors. Lowercase orders are taken to mean the same BVH order.
- An exponential map (expmap, rotation vector) is θ·n in radians.
- Quaternions are (w, x, y, z).
All functions are vectorised over any leading shape (frames, joints, ...). Written here rather than taken
from scipy's Rotation: these few formulas are all the service needs, and scipy is a third of the serving
install and slows start-up (README, Performance; the tests check the conversions against scipy's).
"""

from __future__ import annotations

import numpy as np

from app.errors import InvalidMotion

TWO_PI = 2.0 * np.pi
AXES = "XYZ"
GIMBAL_LOCK = 1e-7  # |cos β| below this: the first and third axes coincide, the third angle is set to 0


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


def _multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of (..., 4) quaternions (w, x, y, z): the rotation b, then a."""
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack([aw * bw - ax * bx - ay * by - az * bz,
                     aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw], axis=-1)


def euler_to_quaternion(angles_deg: np.ndarray, order: str) -> np.ndarray:
    """(..., 3) BVH Euler degrees (intrinsic ``order``) -> (..., 4) unit quaternions (w, x, y, z)."""
    angles = _last3(angles_deg, "Euler angles")
    half = np.radians(angles) / 2.0
    q = None
    for k, axis in enumerate(_order(order)):  # intrinsic: q = q_first ⊗ q_second ⊗ q_third
        elementary = np.zeros(angles.shape[:-1] + (4,))
        elementary[..., 0] = np.cos(half[..., k])
        elementary[..., 1 + AXES.index(axis)] = np.sin(half[..., k])
        q = elementary if q is None else _multiply(q, elementary)
    return q


def _canonical(q: np.ndarray) -> np.ndarray:
    """Normalised, with w >= 0: each rotation has one such quaternion (up to w = 0, which keeps its sign)."""
    if not np.isfinite(q).all():
        raise InvalidMotion("quaternions must be finite numbers")
    norm = np.linalg.norm(q, axis=-1, keepdims=True)
    if not (norm > 0).all():
        raise InvalidMotion("quaternions must have a norm above zero")
    q = q / norm
    return np.where(q[..., :1] < 0, -q, q)


def quaternion_to_expmap(quaternions: np.ndarray) -> np.ndarray:
    """(..., 4) quaternions (w, x, y, z), any norm > 0 -> (..., 3) rotation vectors with θ in [0, π]."""
    q = np.asarray(quaternions, dtype=np.float64)
    if q.ndim == 0 or q.shape[-1] != 4:
        raise InvalidMotion(f"quaternions must have shape (..., 4), got {q.shape}")
    q = _canonical(q)
    sine = np.linalg.norm(q[..., 1:], axis=-1)  # sin(θ/2)
    theta = 2.0 * np.arctan2(sine, q[..., 0])
    small = theta < 1e-3  # θ / sin(θ/2) by its series, where the division loses digits
    safe = np.where(small, 1.0, sine)
    scale = np.where(small, 2.0 + theta**2 / 12.0 + 7.0 * theta**4 / 2880.0, theta / safe)
    return scale[..., None] * q[..., 1:]


def expmap_to_quaternion(expmap: np.ndarray) -> np.ndarray:
    """(..., 3) rotation vectors -> (..., 4) unit quaternions (w, x, y, z) with w >= 0."""
    vectors = _last3(expmap, "exponential maps")
    theta = np.linalg.norm(vectors, axis=-1)
    small = theta < 1e-3  # sin(θ/2) / θ by its series
    scale = np.where(small, 0.5 - theta**2 / 48.0 + theta**4 / 3840.0, np.sin(theta / 2.0) / np.where(small, 1.0, theta))
    w = np.cos(theta / 2.0)
    sign = np.where(w < 0, -1.0, 1.0)  # θ past π (continuous expmaps): the other quaternion of the rotation
    return np.concatenate([(sign * w)[..., None], (sign * scale)[..., None] * vectors], axis=-1)


def quaternion_to_matrix(quaternions: np.ndarray) -> np.ndarray:
    """(..., 4) unit quaternions (w, x, y, z) -> (..., 3, 3) rotation matrices (column vectors)."""
    w, x, y, z = np.moveaxis(np.asarray(quaternions, dtype=np.float64), -1, 0)
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], axis=-1),
        np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], axis=-1),
        np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], axis=-1),
    ], axis=-2)


def expmap_to_matrix(expmap: np.ndarray) -> np.ndarray:
    """(..., 3) rotation vectors -> (..., 3, 3) rotation matrices."""
    return quaternion_to_matrix(expmap_to_quaternion(expmap))


def euler_to_matrix(angles_deg: np.ndarray, order: str) -> np.ndarray:
    """(..., 3) BVH Euler degrees -> (..., 3, 3) rotation matrices."""
    return quaternion_to_matrix(euler_to_quaternion(angles_deg, order))


def euler_to_expmap(angles_deg: np.ndarray, order: str) -> np.ndarray:
    """(..., 3) Euler degrees in ``order`` -> (..., 3) rotation vector (radians), θ in [0, π]."""
    return quaternion_to_expmap(euler_to_quaternion(angles_deg, order))


def _entry(q: np.ndarray, row: int, column: int) -> np.ndarray:
    """One entry of the rotation matrix of (..., 4) unit quaternions, without building the matrix."""
    v = q[..., 1:]
    if row == column:
        others = [a for a in range(3) if a != row]
        return 1.0 - 2.0 * (v[..., others[0]] ** 2 + v[..., others[1]] ** 2)
    third = 3 - row - column
    sign = 1.0 if (column - row) % 3 == 1 else -1.0
    return 2.0 * (v[..., row] * v[..., column] - sign * q[..., 0] * v[..., third])


def quaternion_to_euler(quaternions: np.ndarray, order: str) -> np.ndarray:
    """(..., 4) unit quaternions (w, x, y, z) -> (..., 3) BVH Euler degrees, the middle angle in [-90, 90].

    For R = R_i(a)·R_j(b)·R_k(c), with s = +1 when i, j, k run cyclically (XYZ, YZX, ZXY) and -1 otherwise:
    R[i, k] = s·sin b, and a, c follow from the two other entries of row i and column k. At gimbal lock
    (cos b = 0) only a ± c is defined: c is set to 0 and a read from column j.
    """
    q = np.asarray(quaternions, dtype=np.float64)
    i, j, k = (AXES.index(axis) for axis in _order(order))
    s = 1.0 if (j - i) % 3 == 1 else -1.0
    r_ii, r_ij = _entry(q, i, i), _entry(q, i, j)
    cos_b = np.hypot(r_ii, r_ij)
    b = np.arctan2(s * _entry(q, i, k), cos_b)
    a = np.arctan2(-s * _entry(q, j, k), _entry(q, k, k))
    c = np.arctan2(-s * r_ij, r_ii)
    locked = cos_b < GIMBAL_LOCK
    if locked.any():
        a = np.where(locked, np.arctan2(s * _entry(q, k, j), _entry(q, j, j)), a)
        c = np.where(locked, 0.0, c)
    return np.degrees(np.stack([a, b, c], axis=-1))


def expmap_to_euler(expmap: np.ndarray, order: str) -> np.ndarray:
    """(..., 3) rotation vectors -> (..., 3) Euler degrees in ``order``; at gimbal lock the third angle is 0."""
    return quaternion_to_euler(expmap_to_quaternion(expmap), order)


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
