"""Fréchet Gesture Distance: the Fréchet formula, windows, and an embedding that tells motion apart."""

from __future__ import annotations

import numpy as np
import pytest

from exporter.fgd import WINDOW, GestureEmbedding, frechet_distance, windows


def test_frechet_distance_of_gaussians_matches_the_closed_form() -> None:
    rng = np.random.default_rng(0)
    a = rng.normal(0, 1, (20000, 3))
    b = rng.normal(0, 2, (20000, 3)) + [1.0, 0.0, 0.0]
    # Isotropic: |Δμ|² + Σ (σa - σb)² = 1 + 3 · (1 - 2)² = 4.
    assert frechet_distance(a, b) == pytest.approx(4.0, rel=0.03)
    assert frechet_distance(a, a) == pytest.approx(0.0, abs=1e-8)


def test_windows_cut_overlapping_34_frame_pieces() -> None:
    positions = np.arange(100 * 15 * 3, dtype=float).reshape(100, 15, 3)
    w = windows(positions)
    assert w.shape == (7, WINDOW, 45) and np.array_equal(w[1, 0], positions[10].ravel())
    assert windows(positions[:20]).shape == (0, WINDOW, 45)


def test_embedding_ranks_motion_by_how_unlike_the_reference_it_is() -> None:
    rng = np.random.default_rng(1)
    t = np.arange(400)[:, None, None] / 20.0

    def motion(freq: float, amp: float, seed: int) -> np.ndarray:
        phase = np.random.default_rng(seed).uniform(0, 6, (1, 15, 3))
        return amp * np.sin(2 * np.pi * freq * t + phase)

    train = np.concatenate([windows(motion(1.0, 10.0, s)) for s in range(20)])
    embedding = GestureEmbedding.train(train, epochs=15, seed=0)
    reference = [motion(1.0, 10.0, s) for s in range(20, 30)]
    similar = [motion(1.0, 10.0, s) for s in range(30, 40)]
    still = [np.zeros_like(reference[0]) + rng.normal(0, 0.01, reference[0].shape) for _ in range(10)]
    assert embedding.distance(similar, reference) < embedding.distance(still, reference)
