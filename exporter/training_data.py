"""Training data: a FEATURES folder (written by `exporter dataset`) as normalised arrays and segment batches.

Clips are stored raw; here every stream is normalised with dataset.json's statistics exactly as the
runtime does it: speech (x - mean) / std, motion (p - mean) / scale (inside the generator's tanh range).
A training sample is a segment of L frames plus the speech context around it (past before, future - 1
after) and the previous poses before it; outside the clip both are zeros, i.e. the mean, as at inference.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from exporter.errors import ExporterError
from exporter.model import ModelConfig


@dataclass
class Clip:
    """One clip, normalised, float32, all at the model's frame rate."""

    stem: str
    text: np.ndarray  # (T, text_dim)
    audio: np.ndarray  # (T, audio_dim)
    motion: np.ndarray  # (T, 45) normalised pose


@dataclass
class Batch:
    """Segments ready for the model (all float32 tensors)."""

    text: torch.Tensor  # (B, L + window - 1, Dt) speech context around the segment
    audio: torch.Tensor  # (B, L + window - 1, Da)
    previous: torch.Tensor  # (B, previous_poses * 45) true poses before the segment, oldest first
    motion: torch.Tensor  # (B, L, 45) true poses of the segment
    inside: torch.Tensor  # (B, L + window - 1, 1) 1 for context frames inside the clip, 0 for padding

    def to(self, device: torch.device) -> Batch:
        return Batch(*(t.to(device) for t in (self.text, self.audio, self.previous, self.motion, self.inside)))


def read_dataset_json(features: Path) -> dict[str, Any]:
    path = features / "dataset.json"
    try:
        return json.loads(path.read_text())
    except FileNotFoundError as exc:
        raise ExporterError(f"{path} not found: build the features folder with `python -m exporter dataset`") from exc


def normaliser(stats: dict[str, Any], kind: str) -> tuple[np.ndarray, np.ndarray]:
    """(mean, divisor) of a stream, exactly as the bundle's runtime divides: std for speech, scale for motion.

    `exporter dataset` floors std and scale, so no divisor is zero; training and serving share these numbers.
    """
    from exporter.dataset import (
        audio_statistics,  # the one definition of combined audio kinds
    )

    if kind == "motion":
        mean, div = stats["motion"]["mean"], stats["motion"]["scale"]
    elif kind == "text":
        mean, div = stats["text"]["mean"], stats["text"]["std"]
    else:
        combined = audio_statistics(stats, kind)
        mean, div = combined["mean"], combined["std"]
    return np.asarray(mean, dtype=np.float32), np.asarray(div, dtype=np.float32)


def load_clips(features: Path, dataset: dict[str, Any], split: str, audio_kind: str) -> list[Clip]:
    """The split's clips, normalised."""
    from exporter.dataset import audio_stream

    norm = {k: normaliser(dataset["stats"], k) for k in ("text", audio_kind, "motion")}
    clips = []
    for stem in dataset["splits"].get(split, []):
        with np.load(features / "clips" / f"{stem}.npz") as npz:
            data = {k: npz[k] for k in npz.files}
        streams = {"text": data["text"], audio_kind: audio_stream(data, audio_kind), "motion": data["motion"]}
        text, audio, motion = (((streams[k] - norm[k][0]) / norm[k][1]).astype(np.float32) for k in norm)
        clips.append(Clip(stem, text, audio, motion))
    return clips


class SegmentSampler:
    """All segments of `frames` frames, `hop` apart, from the clips; shuffled batches per epoch."""

    def __init__(self, clips: list[Clip], config: ModelConfig, frames: int, hop: int) -> None:
        self.config, self.frames = config, frames
        c = config
        self.before = max(c.past, c.previous_poses)  # zero frames prepended to every clip
        self.after = c.future - 1
        # Padding once per clip turns every sample into plain slices.
        self.padded = [
            (self._pad(k.text), self._pad(k.audio), self._pad(k.motion), self._pad(np.ones((len(k.motion), 1), np.float32)))
            for k in clips
        ]
        self.index = [
            (i, start) for i, k in enumerate(clips) for start in range(0, len(k.motion) - frames + 1, hop)
        ]

    def _pad(self, x: np.ndarray) -> np.ndarray:
        return np.pad(x, ((self.before, self.after), (0, 0)))

    def __len__(self) -> int:
        return len(self.index)

    def batches(self, batch_size: int, rng: np.random.Generator, limit: int | None = None) -> list[list[int]]:
        """Shuffled segment ids grouped into batches (the last one may be smaller); at most `limit`."""
        order = rng.permutation(len(self.index))
        groups = [order[i : i + batch_size].tolist() for i in range(0, len(order), batch_size)]
        return groups[:limit] if limit is not None else groups

    def batch(self, ids: list[int]) -> Batch:
        c, n = self.config, self.frames
        texts, audios, prevs, motions, insides = [], [], [], [], []
        for i in ids:
            clip, start = self.index[i]
            text, audio, motion, inside = self.padded[clip]
            s = start + self.before  # segment start in padded coordinates
            texts.append(text[s - c.past : s + n + c.future - 1])
            audios.append(audio[s - c.past : s + n + c.future - 1])
            insides.append(inside[s - c.past : s + n + c.future - 1])
            prevs.append(motion[s - c.previous_poses : s].reshape(-1))
            motions.append(motion[s : s + n])
        return Batch(*(torch.from_numpy(np.stack(x)) for x in (texts, audios, prevs, motions, insides)))
