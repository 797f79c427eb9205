"""Resampling motion between frame rates by quaternion slerp (rotations) and linear interpolation (positions).

Frame count rule: ``n_out = floor((n_in - 1) · dst / src) + 1``. Output frame k sits at time k / dst, the
first output frame is the first input frame (t = 0), and no output frame lies after the last input frame,
so nothing is extrapolated. 60 → 20 FPS therefore keeps every third frame exactly; 20 → 60 interpolates
two frames between each pair. No low-pass filter is applied before decimation (the paper does not either).
"""

from __future__ import annotations

import math

import numpy as np

from app.errors import InvalidMotion
from app.motion.rotations import continuous_expmap, expmap_to_quaternion, quaternion_to_expmap


def resample_count(n_in: int, src_fps: float, dst_fps: float) -> int:
    """Frames after resampling ``n_in`` frames from ``src_fps`` to ``dst_fps`` (rule in the module docstring)."""
    if not (src_fps > 0 and dst_fps > 0):
        raise InvalidMotion(f"frame rates must be positive, got {src_fps} -> {dst_fps}")
    if n_in <= 0:
        return 0
    # The tiny epsilon keeps exact ratios exact despite float division (e.g. 3 * 20/60 must give 1, not 0.999…).
    return math.floor((n_in - 1) * dst_fps / src_fps + 1e-9) + 1


def _source_positions(n_in: int, src_fps: float, dst_fps: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For each output frame: the source frame before it, the one after, and the fraction between them."""
    n_out = resample_count(n_in, src_fps, dst_fps)
    where = np.minimum(np.arange(n_out) * (src_fps / dst_fps), n_in - 1)
    lower = np.floor(where + 1e-9).astype(int).clip(0, n_in - 1)
    alpha = np.clip(where - lower, 0.0, 1.0)
    alpha[alpha < 1e-9] = 0.0
    upper = np.minimum(lower + 1, n_in - 1)
    return lower, upper, alpha


def slerp_quaternions(q0: np.ndarray, q1: np.ndarray, alpha: np.ndarray) -> np.ndarray:
    """Shortest-path slerp of (..., 4) unit quaternions; ``alpha`` broadcasts over the leading shape."""
    q1 = np.where((np.sum(q0 * q1, axis=-1) < 0)[..., None], -q1, q1)  # q and -q are the same rotation
    dot = np.clip(np.sum(q0 * q1, axis=-1), -1.0, 1.0)[..., None]
    a = np.asarray(alpha, dtype=np.float64)[..., None]
    omega = np.arccos(dot)
    sin_omega = np.sin(omega)
    near = sin_omega < 1e-6  # nearly equal: lerp is exact to rounding and avoids 0/0
    safe = np.where(near, 1.0, sin_omega)
    w0 = np.where(near, 1.0 - a, np.sin((1.0 - a) * omega) / safe)
    w1 = np.where(near, a, np.sin(a * omega) / safe)
    out = w0 * q0 + w1 * q1
    return out / np.linalg.norm(out, axis=-1, keepdims=True)


def resample_quaternions(quaternions: np.ndarray, src_fps: float, dst_fps: float) -> np.ndarray:
    """(frames, ..., 4) quaternions at ``src_fps`` -> (frames', ..., 4) at ``dst_fps`` by slerp."""
    q = np.asarray(quaternions, dtype=np.float64)
    lower, upper, alpha = _source_positions(q.shape[0], src_fps, dst_fps)
    return slerp_quaternions(q[lower], q[upper], alpha.reshape((-1,) + (1,) * (q.ndim - 2)))


def resample_linear(values: np.ndarray, src_fps: float, dst_fps: float) -> np.ndarray:
    """(frames, ...) values (positions) at ``src_fps`` -> (frames', ...) at ``dst_fps``, linear in time."""
    v = np.asarray(values, dtype=np.float64)
    lower, upper, alpha = _source_positions(v.shape[0], src_fps, dst_fps)
    a = alpha.reshape((-1,) + (1,) * (v.ndim - 1))
    return (1.0 - a) * v[lower] + a * v[upper]


def resample_expmap(features: np.ndarray, src_fps: float, dst_fps: float) -> np.ndarray:
    """(frames, J*3) or (frames, J, 3) expmaps -> same layout at ``dst_fps``, slerped and kept continuous."""
    x = np.asarray(features, dtype=np.float64)
    if x.ndim not in (2, 3) or x.shape[-1] % 3:
        raise InvalidMotion(f"expmap features must be (frames, J*3) or (frames, J, 3), got {x.shape}")
    if src_fps == dst_fps:
        return x.copy()
    rotations = x.reshape(x.shape[0], -1, 3)
    q = resample_quaternions(expmap_to_quaternion(rotations), src_fps, dst_fps)
    out = continuous_expmap(quaternion_to_expmap(q))
    return out.reshape((out.shape[0],) + x.shape[1:])
