"""Fixtures made by the suite itself: tones written to WAV bytes with soundfile, TextGrids as text."""

from __future__ import annotations

import io
from collections.abc import Callable

import numpy as np
import pytest
import soundfile as sf

from app.speech.audio import SAMPLE_RATE, Audio


def tone(freq: float, seconds: float, rate: int, amplitude: float = 0.5) -> np.ndarray:
    """(n,) float64 sine, n = round(seconds × rate)."""
    t = np.arange(round(seconds * rate)) / rate
    return amplitude * np.sin(2 * np.pi * freq * t)


def wav_bytes(
    samples: np.ndarray, rate: int, *, subtype: str = "PCM_16", container: str = "WAV", endian: str = "FILE"
) -> bytes:
    """Encode (n,) or (n, channels) samples in ±1 as WAV bytes."""
    buffer = io.BytesIO()
    sf.write(buffer, samples, rate, subtype=subtype, format=container, endian=endian)
    return buffer.getvalue()


MakeWav = Callable[..., bytes]


@pytest.fixture
def make_wav() -> MakeWav:
    """Factory: make_wav(seconds=0.5, rate=16000, channels=1, freq=440, subtype="PCM_16", container="WAV")."""

    def make(
        seconds: float = 0.5,
        rate: int = SAMPLE_RATE,
        channels: int = 1,
        freq: float = 440.0,
        subtype: str = "PCM_16",
        container: str = "WAV",
        endian: str = "FILE",
    ) -> bytes:
        mono = tone(freq, seconds, rate)
        return wav_bytes(np.repeat(mono[:, None], channels, axis=1), rate, subtype=subtype, container=container,
                         endian=endian)

    return make


def audio_of(samples: np.ndarray) -> Audio:
    """An Audio at SAMPLE_RATE straight from samples (skips WAV encoding)."""
    samples = np.asarray(samples, dtype=np.float32)
    return Audio(samples=samples, sample_rate=SAMPLE_RATE, duration=len(samples) / SAMPLE_RATE)


def peak_frequency(samples: np.ndarray, rate: int) -> float:
    """Frequency of the largest FFT bin, refined by parabolic interpolation of the log magnitude."""
    spectrum = np.abs(np.fft.rfft(samples * np.hanning(len(samples))))
    k = int(np.argmax(spectrum[1:-1])) + 1
    a, b, c = np.log(spectrum[k - 1 : k + 2] + 1e-20)
    shift = 0.5 * (a - c) / (a - 2 * b + c)
    return (k + shift) * rate / len(samples)


def textgrid_text(*tiers: tuple[str, list[tuple[float, float, str]]]) -> str:
    """A long-format TextGrid of 2 s with these interval tiers, as Praat writes it."""
    head = f'File type = "ooTextFile"\nObject class = "TextGrid"\n\nxmin = 0\nxmax = 2\ntiers? <exists>\nsize = {len(tiers)}\nitem []:\n'
    body = ""
    for t, (name, intervals) in enumerate(tiers, start=1):
        body += (f'    item [{t}]:\n        class = "IntervalTier"\n        name = "{name}"\n        xmin = 0\n'
                 f"        xmax = 2\n        intervals: size = {len(intervals)}\n")
        for i, (a, b, w) in enumerate(intervals, start=1):
            body += f'        intervals [{i}]:\n            xmin = {a}\n            xmax = {b}\n            text = "{w}"\n'
    return head + body
