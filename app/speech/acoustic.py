"""Acoustic features on the model's frame clock: MFCC, log-mel and prosody, one row per frame.

Every feature has exactly ``frame_count(audio.duration)`` rows, row i describing the audio centred at
i / FPS seconds (sample i × HOP). Frames are cut directly at those centres (zero padding at the
edges), so no trim-or-pad guesswork is needed and training and serving see identical frames.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import lru_cache

import numpy as np

from app.speech.audio import HOP, SAMPLE_RATE, Audio, frame_count
from app.speech.lazy_frames import LazyFrames

AUDIO_FEATURES: dict[str, int] = {"mfcc": 26, "mel": 64, "prosody": 2, "mfcc+prosody": 28, "mel+prosody": 66}

N_FFT = 2 * HOP  # 100 ms Hann window at 50 % overlap: every sample weighs the same (COLA)
MFCC_MELS = 26  # the paper's "26 Mel-spaced filterbanks"
MEL_FLOOR = 1e-10  # power floor: digital silence → -100 dB instead of -inf
PITCH_WINDOW = HOP  # 50 ms, tiling the signal: ≥ 3 periods of the lowest pitch searched
PITCH_FMIN, PITCH_FMAX = 60.0, 500.0  # Hz, the range of adult speech
YIN_THRESHOLD = 0.15  # first dip of the normalised difference below this is the period (YIN)
VOICED_MAX = 0.35  # a best dip above this means no periodicity: unvoiced
SILENT_POWER = 1e-7  # mean square below -70 dBFS is silence: unvoiced
ENERGY_FLOOR = 1e-10  # log energy of digital silence = ln(1e-10) ≈ -23
_BLOCK = 2048  # frames per FFT batch: bounds memory on ten-minute training clips


def mfcc_frames(audio: Audio, n_mfcc: int = 26) -> np.ndarray:
    """(frames, n_mfcc) float32 MFCCs: DCT-II (orthonormal) of the dB log-mel of ≥ 26 bands."""
    return _mfcc(_power_spectrum(_samples(audio), frame_count(audio.duration)), n_mfcc)


def mel_frames(audio: Audio, n_mels: int = 64) -> np.ndarray:
    """(frames, n_mels) float32 log-mel power in dB (absolute reference, so loudness is kept)."""
    return _log_mel(_power_spectrum(_samples(audio), frame_count(audio.duration)), n_mels)


def prosody_frames(audio: Audio) -> np.ndarray:
    """(frames, 2) float32: [ln f0 in Hz, or 0 when unvoiced; ln mean-square energy]."""
    return _prosody(_samples(audio), frame_count(audio.duration))


def all_audio_frames(audio: Audio) -> dict[str, np.ndarray]:
    """The three base features at once (one STFT shared by MFCC and mel), for dataset building."""
    samples, n_frames = _samples(audio), frame_count(audio.duration)
    power = _power_spectrum(samples, n_frames)
    return {"mfcc": _mfcc(power, AUDIO_FEATURES["mfcc"]), "mel": _log_mel(power, AUDIO_FEATURES["mel"]),
            "prosody": _prosody(samples, n_frames)}


def audio_frames(audio: Audio, kind: str) -> np.ndarray:
    """(frames, AUDIO_FEATURES[kind]) float32 for a model's audio input kind, e.g. "mfcc+prosody"."""
    return audio_frames_at(_samples(audio), kind, 0, frame_count(audio.duration))


def audio_frames_at(samples: np.ndarray, kind: str, first: int, count: int) -> np.ndarray:
    """Rows ``first .. first + count - 1`` of :func:`audio_frames`, from 16 kHz samples that start at sample 0.

    Row i reads only samples i × HOP ± N_FFT / 2, zeros beyond the array: a live stream gets exactly the
    offline frames once it holds the samples up to (i + 1) × HOP (or its last sample).
    """
    if kind not in AUDIO_FEATURES:
        raise ValueError(f"unknown audio feature kind {kind!r}; expected one of {sorted(AUDIO_FEATURES)}")
    samples = np.asarray(samples, dtype=np.float32)
    parts = []
    for part in kind.split("+"):
        if part == "mfcc":
            parts.append(_mfcc(_power_spectrum(samples, count, first), AUDIO_FEATURES["mfcc"]))
        elif part == "mel":
            parts.append(_log_mel(_power_spectrum(samples, count, first), AUDIO_FEATURES["mel"]))
        else:
            parts.append(_prosody(samples, count, first))
    return parts[0] if len(parts) == 1 else np.concatenate(parts, axis=1)


class AcousticFrames(LazyFrames):
    """:func:`audio_frames` of ``audio`` computed block by block as rows are asked for, each block through
    ``transform`` (the model's normalisation) once: the first frames of a long utterance wait only for the
    spectra of its first block, not of the whole recording. Rows equal :func:`audio_frames`'s.
    """

    def __init__(self, audio: Audio, kind: str, transform: Callable[[np.ndarray], np.ndarray] = lambda rows: rows) -> None:
        if kind not in AUDIO_FEATURES:
            raise ValueError(f"unknown audio feature kind {kind!r}; expected one of {sorted(AUDIO_FEATURES)}")
        super().__init__(frame_count(audio.duration), AUDIO_FEATURES[kind])
        self._samples: np.ndarray | None = _samples(audio)
        self._kind, self._transform = kind, transform

    def _compute(self, start: int, stop: int, out: np.ndarray) -> None:
        assert self._samples is not None  # rows are computed once, in order
        out[:] = self._transform(audio_frames_at(self._samples, self._kind, start, stop - start))
        if stop == self.shape[0]:
            self._samples = None  # every row is in: the recording (19 MB for 5 minutes) can go


def _prosody(samples: np.ndarray, n_frames: int, first: int = 0) -> np.ndarray:
    return np.stack([_log_pitch(samples, n_frames, first), _log_energy(samples, n_frames, first)],
                    axis=1).astype(np.float32)


def _samples(audio: Audio) -> np.ndarray:
    if audio.sample_rate != SAMPLE_RATE:
        raise ValueError(f"features need audio at {SAMPLE_RATE} Hz (decode_wav gives it), got {audio.sample_rate}")
    return np.asarray(audio.samples, dtype=np.float32)


def _frames(samples: np.ndarray, n_frames: int, width: int, first: int = 0) -> np.ndarray:
    """(n_frames, width) read-only view; row k covers samples centred on (first + k) × HOP, zeros beyond the ends."""
    start = first * HOP - width // 2  # sample index of the first row's first sample (negative: padding)
    padded = np.zeros(max(n_frames - 1, 0) * HOP + width, dtype=samples.dtype)
    lo, hi = max(start, 0), min(start + len(padded), len(samples))
    if hi > lo:
        padded[lo - start : hi - start] = samples[lo:hi]
    return np.lib.stride_tricks.sliding_window_view(padded, width)[::HOP][:n_frames]


@lru_cache(maxsize=4)
def _hann(width: int) -> np.ndarray:
    return np.hanning(width + 1)[:-1].astype(np.float32)  # periodic Hann, as librosa uses


def _hz_to_mel(hz: np.ndarray) -> np.ndarray:
    """Slaney's mel scale (librosa's default): linear to 1 kHz, logarithmic above."""
    hz = np.asarray(hz, dtype=np.float64)
    linear = hz / (200.0 / 3.0)
    return np.where(hz >= 1000.0, 15.0 + np.log(np.maximum(hz, 1e-10) / 1000.0) / (np.log(6.4) / 27.0), linear)


def _mel_to_hz(mel: np.ndarray) -> np.ndarray:
    mel = np.asarray(mel, dtype=np.float64)
    return np.where(mel >= 15.0, 1000.0 * np.exp((np.log(6.4) / 27.0) * (mel - 15.0)), mel * (200.0 / 3.0))


@lru_cache(maxsize=8)
def _mel_basis(n_mels: int) -> np.ndarray:
    """(n_fft // 2 + 1, n_mels) Slaney-normalised triangular filters, 0 Hz to Nyquist, for a right product.

    The same filters as librosa.filters.mel (a test checks it), built here because importing
    librosa.filters pulls in scipy.signal and costs seconds at start-up.
    """
    fft_hz = np.fft.rfftfreq(N_FFT, 1.0 / SAMPLE_RATE)
    edges = _mel_to_hz(np.linspace(_hz_to_mel(0.0), _hz_to_mel(SAMPLE_RATE / 2), n_mels + 2))
    widths = np.diff(edges)
    ramps = edges[:, None] - fft_hz[None, :]
    rising, falling = -ramps[:-2] / widths[:-1, None], ramps[2:] / widths[1:, None]
    filters = np.maximum(0.0, np.minimum(rising, falling)) * (2.0 / (edges[2:] - edges[:-2]))[:, None]
    return np.ascontiguousarray(filters.T, dtype=np.float32)


def _power_spectrum(samples: np.ndarray, n_frames: int, first: int = 0) -> np.ndarray:
    """(frames, N_FFT // 2 + 1) float32 |STFT|² with a Hann window, in blocks to bound memory."""
    frames, window = _frames(samples, n_frames, N_FFT, first), _hann(N_FFT)
    power = np.empty((n_frames, N_FFT // 2 + 1), dtype=np.float32)
    for start in range(0, n_frames, _BLOCK):
        spectrum = np.fft.rfft(frames[start : start + _BLOCK] * window, axis=1)
        power[start : start + _BLOCK] = spectrum.real**2 + spectrum.imag**2
    return power


def _log_mel(power: np.ndarray, n_mels: int) -> np.ndarray:
    mel = power @ _mel_basis(n_mels)
    return (10.0 * np.log10(np.maximum(mel, MEL_FLOOR))).astype(np.float32)


def _mfcc(power: np.ndarray, n_mfcc: int) -> np.ndarray:
    log_mel = _log_mel(power, max(MFCC_MELS, n_mfcc))
    return (log_mel.astype(np.float64) @ _dct_basis(log_mel.shape[1], n_mfcc)).astype(np.float32)


@lru_cache(maxsize=4)
def _dct_basis(n: int, keep: int) -> np.ndarray:
    """(n, keep) orthonormal DCT-II for a right product: the first ``keep`` coefficients of each row.

    For 26 bands a product is as fast as an FFT-based DCT, and it needs no scipy; it gives the numbers of
    scipy.fft.dct(type=2, norm="ortho") (a test checks it).
    """
    k, i = np.meshgrid(np.arange(keep), np.arange(n))
    basis = np.cos(np.pi * (2 * i + 1) * k / (2 * n)) * np.sqrt(2.0 / n)
    basis[:, 0] /= np.sqrt(2.0)
    return basis


def _fast_length(n: int) -> int:
    """The smallest 2·3·5-smooth length >= n: an FFT of it is fast."""
    while True:
        m = n
        for p in (2, 3, 5):
            while m % p == 0:
                m //= p
        if m == 1:
            return n
        n += 1


def _log_energy(samples: np.ndarray, n_frames: int, first: int = 0) -> np.ndarray:
    """(frames,) ln of the Hann-weighted mean square over the N_FFT window."""
    frames, weights = _frames(samples, n_frames, N_FFT, first), _hann(N_FFT) ** 2
    energy = np.empty(n_frames, dtype=np.float64)
    for start in range(0, n_frames, _BLOCK):
        block = frames[start : start + _BLOCK]
        energy[start : start + _BLOCK] = (block * block) @ weights / weights.sum()
    return np.log(np.maximum(energy, ENERGY_FLOOR))


def _log_pitch(samples: np.ndarray, n_frames: int, first: int = 0) -> np.ndarray:
    """(frames,) ln f0 by YIN (de Cheveigné & Kawahara 2002), vectorised over frames; 0 when unvoiced.

    Two orders of magnitude cheaper than librosa.pyin and enough for a prosody input: the
    difference function comes from one FFT autocorrelation per frame (float32 is ample for
    thresholds of 0.15).
    """
    tau_min, tau_max = int(SAMPLE_RATE // PITCH_FMAX), int(np.ceil(SAMPLE_RATE / PITCH_FMIN))
    n_fft = _fast_length(PITCH_WINDOW + tau_max)  # no circular wrap up to tau_max
    frames = _frames(samples, n_frames, PITCH_WINDOW, first)
    lags = np.arange(tau_max + 1)
    pitch = np.zeros(n_frames, dtype=np.float64)
    for start in range(0, n_frames, _BLOCK):
        x = frames[start : start + _BLOCK]
        spectrum = np.fft.rfft(x, n_fft, axis=1)
        acf = np.fft.irfft(spectrum.real**2 + spectrum.imag**2, n_fft, axis=1)[:, : tau_max + 1]
        # d[τ] = Σ_{j<W-τ} (x[j] - x[j+τ])² = Σ_{j<W-τ} x[j]² + Σ_{j≥τ} x[j]² - 2 acf[τ]
        cumulative = np.zeros((len(x), PITCH_WINDOW + 1), dtype=np.float32)
        np.cumsum(x * x, axis=1, out=cumulative[:, 1:])
        total = cumulative[:, -1:]
        head = cumulative[:, PITCH_WINDOW : PITCH_WINDOW - tau_max - 1 : -1]  # Σ_{j<W-τ} x², τ = 0..tau_max
        diff = np.maximum(head + (total - cumulative[:, : tau_max + 1]) - 2.0 * acf, 0.0)
        # Cumulative-mean normalisation: d'[τ] = d[τ] τ / Σ_{k≤τ} d[k]; silence (0/0) counts as aperiodic.
        running = np.cumsum(diff[:, 1:], axis=1)
        norm = np.ones_like(diff)
        np.divide(diff[:, 1:] * lags[1:], running, out=norm[:, 1:], where=running > 1e-12)
        pitch[start : start + len(x)] = _pick_period(norm, tau_min, tau_max, total[:, 0] / PITCH_WINDOW)
    return pitch


def _pick_period(norm: np.ndarray, tau_min: int, tau_max: int, power: np.ndarray) -> np.ndarray:
    """ln f0 per row of d': first trough below YIN_THRESHOLD, else the deepest; parabolic refinement."""
    inner = norm[:, tau_min : tau_max]  # candidates τ with both neighbours in range
    left, right = norm[:, tau_min - 1 : tau_max - 1], norm[:, tau_min + 1 : tau_max + 1]
    trough = (inner < left) & (inner <= right)
    good = trough & (inner < YIN_THRESHOLD)
    rows = np.arange(len(norm))
    best = np.where(good.any(axis=1), good.argmax(axis=1), np.where(trough, inner, np.inf).argmin(axis=1))
    tau = best + tau_min
    depth = norm[rows, tau]
    a, b, c = norm[rows, tau - 1], depth, norm[rows, tau + 1]
    curvature = a - 2.0 * b + c
    shift = np.divide(0.5 * (a - c), curvature, out=np.zeros_like(b), where=curvature > 0)
    f0 = SAMPLE_RATE / (tau + np.clip(shift, -0.5, 0.5))
    voiced = trough.any(axis=1) & (depth < VOICED_MAX) & (power > SILENT_POWER)
    return np.where(voiced, np.log(f0), 0.0)
