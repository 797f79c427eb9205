"""Shared pieces of the benchmark scripts: a speech-like test signal and a warm timer."""

from __future__ import annotations

import os
import statistics
import time
from collections.abc import Callable

import numpy as np


def speechlike(seconds: float, rate: int, channels: int = 1) -> np.ndarray:
    """(samples, channels) float32: a gliding harmonic tone, syllable-rate amplitude modulation, a little noise."""
    rng = np.random.default_rng(0)
    t = np.arange(int(seconds * rate)) / rate
    f0 = 140 + 40 * np.sin(2 * np.pi * 0.3 * t)
    phase = 2 * np.pi * np.cumsum(f0) / rate
    voice = sum(np.sin(k * phase) / k for k in range(1, 8)) * (0.5 + 0.5 * np.sin(2 * np.pi * 4 * t)) ** 2
    mono = 0.2 * voice + 0.01 * rng.standard_normal(t.size)
    return np.repeat(mono[:, None], channels, axis=1).astype(np.float32)


def timed(step: Callable[[], object], repeats: int) -> tuple[float, float, float]:
    """(best wall ms, median wall ms, best process-CPU ms) of warm runs; CPU time is least disturbed by load."""
    step()  # warm: caches, allocator arenas, lazy imports
    walls, cpus = [], []
    for _ in range(repeats):
        wall, cpu = time.perf_counter(), time.process_time()
        step()
        cpus.append((time.process_time() - cpu) * 1e3)
        walls.append((time.perf_counter() - wall) * 1e3)
    return min(walls), statistics.median(walls), min(cpus)


def print_steps(title: str, steps: dict[str, Callable[[], object]], repeats: int) -> None:
    """Time each step warm and print one table row per step, under a line naming the machine's state."""
    print(f"{title}, {repeats} warm runs, {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f}")
    width = max(len(name) for name in steps) + 2
    print(f"{'step':{width}s} {'best ms':>9s} {'median ms':>10s} {'best CPU ms':>12s}")
    for name, step in steps.items():
        best, median, cpu = timed(step, repeats)
        print(f"{name:{width}s} {best:9.2f} {median:10.2f} {cpu:12.2f}")
