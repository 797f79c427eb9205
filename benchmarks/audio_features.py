"""Warm timings of WAV decoding and acoustic features for 30 s of speech-like audio.

Run: python -m benchmarks.audio_features [--seconds 30] [--repeats 15]
Prints the best and median wall time of N warm runs per step and the best process CPU time (best
is the figure least disturbed by other load on the machine; the load average is printed too).
"""

from __future__ import annotations

import argparse
import io
from collections.abc import Callable

import soundfile as sf
import soxr

import numpy as np

from app.speech.acoustic import (
    N_FFT,
    AcousticFrames,
    all_audio_frames,
    audio_frames,
    mel_frames,
    mfcc_frames,
    prosody_frames,
)
from app.speech.audio import SAMPLE_RATE, decode_wav, probe_wav
from benchmarks.timing import print_steps, speechlike

BLOCK_ROWS = 120  # about one encoder block of the service (100 frames and the halo of 29)


def in_blocks(audio: object) -> None:
    """MFCC as a request computes them: AcousticFrames sliced block by block, as the speech encoder reads it."""
    frames = AcousticFrames(audio, "mfcc")  # type: ignore[arg-type]
    for start in range(0, len(frames), BLOCK_ROWS):
        frames[start : start + BLOCK_ROWS]


def fft_steps(n_frames: int) -> dict[str, Callable[[], object]]:
    """The service's FFT (numpy) over the frames in blocks, and scipy's for comparison where it is installed
    (a test dependency, not the service's)."""
    windows = np.random.default_rng(0).standard_normal((n_frames, N_FFT)).astype(np.float32)

    def blocks(rfft: Callable[..., np.ndarray]) -> None:
        for start in range(0, n_frames, BLOCK_ROWS):
            rfft(windows[start : start + BLOCK_ROWS], axis=1)

    steps: dict[str, Callable[[], object]] = {"  of which numpy rfft, float32, in blocks": lambda: blocks(np.fft.rfft)}
    try:
        import scipy.fft
    except ImportError:
        return steps
    steps["  (scipy rfft, for comparison)"] = lambda: blocks(scipy.fft.rfft)
    return steps


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=30.0)
    parser.add_argument("--repeats", type=int, default=15)
    args = parser.parse_args()

    buffer = io.BytesIO()
    source = speechlike(args.seconds, 44100, 2)
    sf.write(buffer, source, 44100, subtype="PCM_16", format="WAV")
    wav = buffer.getvalue()
    audio = decode_wav(wav)
    mono44 = source[:, 0].copy()

    steps: dict[str, Callable[[], object]] = {
        "probe_wav (header only)": lambda: probe_wav(wav),
        "decode_wav 44.1k stereo PCM16 -> 16k mono": lambda: decode_wav(wav),
        "  of which sf.read (int16, as decode_wav reads)": lambda: sf.read(io.BytesIO(wav), dtype="int16", always_2d=True),
        "  (sf.read float32, libsndfile converting)": lambda: sf.read(io.BytesIO(wav), dtype="float32", always_2d=True),
        "  of which soxr HQ 44.1k->16k (mono)": lambda: soxr.resample(mono44, 44100, SAMPLE_RATE, quality="HQ"),
        "  (soxr VHQ, for comparison)": lambda: soxr.resample(mono44, 44100, SAMPLE_RATE, quality="VHQ"),
        "mfcc_frames (26)": lambda: mfcc_frames(audio),
        f"mfcc in {BLOCK_ROWS}-row blocks (AcousticFrames, as a request)": lambda: in_blocks(audio),
        **fft_steps(len(mfcc_frames(audio))),
        "mel_frames (64)": lambda: mel_frames(audio),
        "prosody_frames (pitch, energy)": lambda: prosody_frames(audio),
        "audio_frames('mfcc+prosody')": lambda: audio_frames(audio, "mfcc+prosody"),
        "all_audio_frames (mfcc, mel, prosody)": lambda: all_audio_frames(audio),
    }
    print_steps(f"{args.seconds:g} s of audio", steps, args.repeats)


if __name__ == "__main__":
    main()
