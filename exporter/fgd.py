"""Fréchet Gesture Distance (Yoon et al. 2020, as the GENEA challenges compute it).

A small convolutional autoencoder learns to reconstruct windows of 34 frames of 3D joint positions from
the training split; the FGD of a set of generated windows is the Fréchet distance between the Gaussians
of their embeddings and of the ground truth's (the same formula as FID). Lower is closer; 0 is identical.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np
import torch
from torch import nn

WINDOW = 34  # frames per window, as in GENEA's FGD
STRIDE = 10  # frames between windows
LATENT = 32  # embedding width


def windows(positions: np.ndarray, stride: int = STRIDE) -> np.ndarray:
    """(frames, joints, 3) → (n, WINDOW, joints * 3) overlapping windows (none if the motion is shorter)."""
    flat = positions.reshape(len(positions), -1)
    starts = range(0, len(flat) - WINDOW + 1, stride)
    return np.stack([flat[s : s + WINDOW] for s in starts]) if len(starts) else np.empty((0, WINDOW, flat.shape[1]))


class MotionAutoencoder(nn.Module):
    """Conv1d encoder (34 frames → a LATENT vector) and a mirror decoder; only the encoder is used for FGD."""

    def __init__(self, dim: int) -> None:
        super().__init__()
        self.encoder = nn.Sequential(
            nn.Conv1d(dim, 64, 3, padding=1), nn.LeakyReLU(0.2), nn.Conv1d(64, 64, 4, stride=2, padding=1),  # 17
            nn.LeakyReLU(0.2), nn.Conv1d(64, 128, 3, padding=1), nn.LeakyReLU(0.2), nn.Flatten(),
            nn.Linear(128 * (WINDOW // 2), LATENT),
        )
        self.decoder = nn.Sequential(
            nn.Linear(LATENT, 128 * (WINDOW // 2)), nn.Unflatten(1, (128, WINDOW // 2)), nn.LeakyReLU(0.2),
            nn.ConvTranspose1d(128, 64, 4, stride=2, padding=1), nn.LeakyReLU(0.2), nn.Conv1d(64, dim, 3, padding=1),
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:  # (B, dim, WINDOW) → same
        return self.decoder(self.encoder(x))


class GestureEmbedding:
    """The trained encoder with the normalisation of its training windows."""

    def __init__(self, model: MotionAutoencoder, mean: np.ndarray, std: np.ndarray) -> None:
        self.model, self.mean, self.std = model.eval(), mean, std

    @classmethod
    def train(cls, train_windows: np.ndarray, *, epochs: int = 30, seed: int = 0) -> GestureEmbedding:
        """Fit the autoencoder on (n, WINDOW, dim) windows of the training split (reconstruction MSE, Adam)."""
        if len(train_windows) < 8:
            raise ValueError(f"FGD needs at least 8 training windows of {WINDOW} frames, got {len(train_windows)}")
        torch.manual_seed(seed)
        mean = train_windows.mean(axis=(0, 1))
        std = train_windows.std(axis=(0, 1)) + 1e-6
        data = torch.from_numpy(((train_windows - mean) / std).astype(np.float32)).transpose(1, 2)
        model = MotionAutoencoder(data.shape[1])
        optimiser = torch.optim.Adam(model.parameters(), lr=1e-3)
        generator = torch.Generator().manual_seed(seed)
        for _ in range(epochs):
            for batch in torch.randperm(len(data), generator=generator).split(64):
                optimiser.zero_grad()
                loss = nn.functional.mse_loss(model(data[batch]), data[batch])
                loss.backward()
                optimiser.step()
        return cls(model, mean, std)

    def embed(self, motion_windows: np.ndarray) -> np.ndarray:
        """(n, WINDOW, dim) → (n, LATENT) float64."""
        x = torch.from_numpy(((motion_windows - self.mean) / self.std).astype(np.float32)).transpose(1, 2)
        with torch.no_grad():
            return self.model.encoder(x).numpy().astype(np.float64)

    def distance(self, generated: Iterable[np.ndarray], reference: Iterable[np.ndarray]) -> float:
        """FGD between two collections of (frames, joints, 3) position sequences."""
        a = self.embed(np.concatenate([windows(p) for p in generated]))
        b = self.embed(np.concatenate([windows(p) for p in reference]))
        return frechet_distance(a, b)


def frechet_distance(a: np.ndarray, b: np.ndarray) -> float:
    """‖μa − μb‖² + tr(Σa + Σb − 2 (Σa Σb)^½) of two sets of row vectors."""
    mu_a, mu_b = a.mean(axis=0), b.mean(axis=0)
    cov_a, cov_b = np.cov(a, rowvar=False), np.cov(b, rowvar=False)
    # tr((Σa Σb)^½) is the sum of the square roots of the product's eigenvalues (real and ≥ 0 for two
    # covariance matrices): no matrix square root, and no failure when one set does not move at all.
    eigenvalues = np.linalg.eigvals(cov_a @ cov_b).real
    trace_root = float(np.sum(np.sqrt(np.clip(eigenvalues, 0.0, None))))
    distance = float(np.sum((mu_a - mu_b) ** 2) + np.trace(cov_a) + np.trace(cov_b) - 2.0 * trace_root)
    return max(0.0, distance)  # identical sets can round to a hair below zero
