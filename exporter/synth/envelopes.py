"""Smooth time courses for synthetic motion: minimum-jerk keyframe tracks, beat bumps, slow noise.

Human reaching movements follow the minimum-jerk profile (Flash & Hogan 1985); joining key poses with it
gives zero velocity and acceleration at every key, so acceleration and jerk stay bounded like real motion.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy.signal import butter, sosfiltfilt


def minimum_jerk(u: np.ndarray) -> np.ndarray:
    """0 → 1 over u in [0, 1] with zero velocity and acceleration at both ends; clamped outside."""
    u = np.clip(u, 0.0, 1.0)
    return u**3 * (10.0 - 15.0 * u + 6.0 * u**2)


def keyframe_track(times: Sequence[float], values: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Values (keys, dims) at strictly increasing ``times``, joined by minimum-jerk moves; (len(t), dims).

    Before the first key and after the last the track holds that key's value.
    """
    keys = np.asarray(times, dtype=np.float64)
    values = np.asarray(values, dtype=np.float64).reshape(len(keys), -1)
    if np.any(np.diff(keys) <= 0.0):
        raise ValueError("key times must increase strictly")
    out = np.repeat(values[:1], len(t), axis=0)
    segment = np.clip(np.searchsorted(keys, t, side="right") - 1, 0, len(keys) - 1)
    for k in range(len(keys) - 1):
        mask = segment == k
        s = minimum_jerk((t[mask] - keys[k]) / (keys[k + 1] - keys[k]))[:, None]
        out[mask] = values[k] + s * (values[k + 1] - values[k])
    out[t >= keys[-1]] = values[-1]
    return out


def stroke(t: np.ndarray, apex: float, down: float, up: float) -> np.ndarray:
    """A beat: 0 → 1 over ``down`` seconds ending at ``apex``, back to 0 over ``up`` seconds."""
    rise = minimum_jerk((t - (apex - down)) / down)
    fall = minimum_jerk((t - apex) / up)
    return np.where(t <= apex, rise, 1.0 - fall)


def slow_noise(rng: np.random.Generator, n: int, fps: float, cutoff_hz: float, dims: int = 1) -> np.ndarray:
    """(n, dims) zero-mean unit-variance noise band-limited below ``cutoff_hz`` (zero-phase Butterworth)."""
    pad = int(3 * fps / cutoff_hz)  # filter warm-up, cut off again so the clip edges are not special
    white = rng.standard_normal((n + 2 * pad, dims))
    sos = butter(2, cutoff_hz / (fps / 2.0), output="sos")
    smooth = sosfiltfilt(sos, white, axis=0)[pad: pad + n]
    return smooth / (smooth.std(axis=0, keepdims=True) + 1e-12)
