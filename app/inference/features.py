"""Speech features as one bundle's generator expects them: its audio kind, its text encoder, its statistics.

The extraction itself is app.speech's (the same code built the training set); this module only picks
the bundle's settings and normalises, so train and serve see identical inputs.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from app.errors import InvalidAudio, InvalidBundle
from app.speech.acoustic import AcousticFrames
from app.speech.audio import FPS, Audio, frame_count
from app.speech.text import TextEncoder, TextFrames
from app.speech.transcripts import Transcript


@dataclass(frozen=True)
class SpeechFeatures:
    """Normalised generator inputs for one utterance, all at the bundle's frame rate."""

    text: np.ndarray | TextFrames  # (frames, text_dim) float32, (x - mean) / std; TextFrames: computed as sliced
    audio: np.ndarray | AcousticFrames  # (frames, audio_dim) float32, (x - mean) / std; computed as sliced
    duration: float  # seconds of the original audio

    @property
    def frames(self) -> int:
        return int(self.text.shape[0])

    def cut(self, start: int, stop: int) -> "SpeechFeatures":
        """Frames [start, stop) as features of their own (evaluation segments, chunked requests)."""
        stop = min(stop, self.frames)
        return SpeechFeatures(self.text[start:stop], self.audio[start:stop], max(stop - start, 0) / FPS)


@dataclass(frozen=True)
class Normaliser:
    """Per-feature ``(x - mean) / std`` with the training split's statistics (float32 throughout)."""

    mean: np.ndarray
    std: np.ndarray

    @classmethod
    def from_stats(cls, stats: Mapping[str, Any], dim: int, what: str) -> "Normaliser":
        mean = np.asarray(stats["mean"], dtype=np.float32)
        std = np.asarray(stats["std"], dtype=np.float32)
        if mean.shape != (dim,) or std.shape != (dim,):
            raise InvalidBundle(f"normalisation.{what} has {mean.shape[0]} values, the model takes {dim}.")
        return cls(mean, std)

    def __call__(self, x: np.ndarray) -> np.ndarray:
        return ((x - self.mean) / self.std).astype(np.float32, copy=False)


class FeatureExtractor:
    """Builds :class:`SpeechFeatures` for one bundle from decoded audio and an optional transcript."""

    def __init__(self, manifest: Mapping[str, Any], encoder: TextEncoder | None) -> None:
        features = manifest["features"]
        self.audio_kind: str = features["audio_kind"]
        self.audio_dim: int = int(features["audio_dim"])
        self.text_dim: int = int(features["text_dim"])
        self.sample_rate: int = int(features["sample_rate"])
        self.fps: int = int(manifest["fps"])
        self.use_text: bool = bool(features["use_text"])
        self.use_audio: bool = bool(features["use_audio"])
        self.encoder = encoder
        norm = manifest["normalisation"]
        self.text_norm = Normaliser.from_stats(norm["text"], self.text_dim, "text")
        self.audio_norm = Normaliser.from_stats(norm["audio"], self.audio_dim, "audio")

    def from_frames(self, text: np.ndarray, audio: np.ndarray, duration: float) -> SpeechFeatures:
        """Normalise raw frames that were extracted already (a features folder built by `exporter dataset`)."""
        n = min(len(text), len(audio))
        text = self.text_norm(text[:n]) if self.use_text else np.zeros((n, self.text_dim), np.float32)
        audio = self.audio_norm(audio[:n]) if self.use_audio else np.zeros((n, self.audio_dim), np.float32)
        return SpeechFeatures(np.ascontiguousarray(text), np.ascontiguousarray(audio), float(duration))

    def __call__(self, audio: Audio, transcript: Transcript | None) -> SpeechFeatures:
        if audio.sample_rate != self.sample_rate:
            raise InvalidAudio(
                f"audio is at {audio.sample_rate} Hz but the model was trained at {self.sample_rate} Hz; "
                "decode it with app.speech.audio.decode_wav."
            )
        n = frame_count(audio.duration, self.fps)
        # Ablated streams are still graph inputs; zeros keep the call shape without extracting anything.
        if self.use_audio:  # the bundle's frame rate is the acoustic frames' (verify_bundle checks it)
            # Lazy, as the text below: a block's spectra are computed when the speech encoder reaches it.
            acoustic: np.ndarray | AcousticFrames = AcousticFrames(audio, self.audio_kind, transform=self.audio_norm)
        else:
            acoustic = np.zeros((n, self.audio_dim), np.float32)
        if self.use_text and self.encoder is not None:
            # No transcript: every frame is a frame with no word, i.e. the silence vector.
            words = transcript.words if transcript is not None else ()
            # Lazy: a block's rows are encoded when the speech encoder reaches it (first frames sooner).
            text: np.ndarray | TextFrames = TextFrames(words, n, self.encoder, fps=self.fps, transform=self.text_norm)
        else:
            text = np.zeros((n, self.text_dim), np.float32)
        return SpeechFeatures(text, acoustic, float(audio.duration))
