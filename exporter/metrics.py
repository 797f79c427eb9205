"""The paper's objective metrics (Section IV.A) on 3D joint positions in cm.

Acceleration and jerk are the mean magnitude of the second and third time derivative of every joint's
position (finite differences at the motion's frame rate); RMSE is the root mean squared Euclidean distance
between generated and true joint positions. Gesticulator, which the paper follows, computes them the same way.
"""

from __future__ import annotations

import numpy as np


def _derivative_magnitude(positions: np.ndarray, order: int, fps: float) -> float:
    """Mean |d^order p / dt^order| over frames and joints. positions: (frames, joints, 3) cm."""
    if positions.shape[0] <= order:
        raise ValueError(f"need more than {order} frames, got {positions.shape[0]}")
    derivative = np.diff(positions, n=order, axis=0) * fps**order
    return float(np.linalg.norm(derivative, axis=-1).mean())


def speed(positions: np.ndarray, fps: float) -> float:
    """Mean speed in cm/s. positions: (frames, joints, 3) cm."""
    return _derivative_magnitude(positions, 1, fps)


def acceleration(positions: np.ndarray, fps: float) -> float:
    """Mean acceleration in cm/s². positions: (frames, joints, 3) cm."""
    return _derivative_magnitude(positions, 2, fps)


def jerk(positions: np.ndarray, fps: float) -> float:
    """Mean jerk in cm/s³. positions: (frames, joints, 3) cm."""
    return _derivative_magnitude(positions, 3, fps)


def rmse(positions: np.ndarray, reference: np.ndarray) -> float:
    """Root mean squared joint distance in cm between two (frames, joints, 3) arrays."""
    if positions.shape != reference.shape:
        raise ValueError(f"shapes differ: {positions.shape} vs {reference.shape}")
    return float(np.sqrt(np.sum((positions - reference) ** 2, axis=-1).mean()))


def hands_apart(positions: np.ndarray, other: np.ndarray, joints: tuple[str, ...] | list[str]) -> float:
    """Mean over frames of the farther hand's distance (cm) between two motions: how different two seeds look.

    The hands, because that is where two motions for the same speech are seen to differ; the spine barely moves.
    Every joint counts when a skeleton names no hands.
    """
    picked = [joints.index(name) for name in ("LeftHand", "RightHand") if name in joints] or list(range(len(joints)))
    return float(np.linalg.norm(positions[:, picked] - other[:, picked], axis=-1).max(axis=1).mean())


def summarise(values: list[float]) -> dict[str, float]:
    """Mean and standard deviation over samples, as the paper's tables report them."""
    array = np.asarray(values, dtype=np.float64)
    return {"mean": float(array.mean()), "std": float(array.std())}
