"""Gaussian smoothing of the poses along time, applied as they are made (the manifest's ``smoothing_sigma``).

Why: a generator trained briefly leaves a frame-to-frame tremble in its output (jerk well above capture's at
the same acceleration); a short Gaussian removes it, as the smoothing step of earlier speech-gesture systems
did. It smooths only what is sent: the pose loop still feeds back its own raw poses, as in training.

A frame leaves once ``radius`` frames after it exist, so streaming and live input wait that much longer; the
first and last poses are repeated past the ends. The result does not depend on how the poses arrive: in one
piece or frame by frame, the same frames come out.
"""

from __future__ import annotations

import math

import numpy as np

TRUNCATE = 3.0  # the kernel reaches 3 σ either side


def gaussian_kernel(sigma: float) -> np.ndarray:
    """Normalised weights of offsets -radius .. radius; [1.0] for σ = 0."""
    if sigma <= 0.0:
        return np.ones(1)
    radius = max(1, math.ceil(TRUNCATE * sigma))
    offsets = np.arange(-radius, radius + 1, dtype=np.float64)
    weights = np.exp(-0.5 * (offsets / sigma) ** 2)
    return weights / weights.sum()


class Smoother:
    """Poses in, smoothed poses out as soon as their right-hand neighbours are known; ``finish`` flushes."""

    def __init__(self, sigma: float, dim: int) -> None:
        self._kernel = gaussian_kernel(sigma)
        self.radius = len(self._kernel) // 2
        self._dim = dim
        self._left = np.empty((0, dim))  # the radius frames before the pending ones (their left context)
        self._pending = np.empty((0, dim))  # made but not yet sent

    def push(self, poses: np.ndarray) -> np.ndarray:
        """The frames that can be smoothed now, (n, dim) float64; n may be 0 while the first ones wait."""
        if not self.radius:
            return poses
        if not len(poses):
            return np.empty((0, self._dim))
        if not len(self._left) and not len(self._pending):
            self._left = np.repeat(poses[:1].astype(np.float64), self.radius, axis=0)  # the first pose, held
        self._pending = np.concatenate([self._pending, poses])
        return self._emit(len(self._pending) - self.radius)

    def finish(self) -> np.ndarray:
        """The frames still held, the last pose repeated past the end."""
        if not self.radius or not len(self._pending):
            return np.empty((0, self._dim))
        ready = len(self._pending)
        self._pending = np.concatenate([self._pending, np.repeat(self._pending[-1:], self.radius, axis=0)])
        return self._emit(ready)

    def _emit(self, ready: int) -> np.ndarray:
        if ready <= 0:
            return np.empty((0, self._dim))
        frames = np.concatenate([self._left, self._pending])  # left context, then the pending frames
        out = np.zeros((ready, self._dim))
        for k, weight in enumerate(self._kernel):
            out += weight * frames[k : k + ready]
        self._left = frames[ready : ready + self.radius]
        self._pending = self._pending[ready:]
        return out
