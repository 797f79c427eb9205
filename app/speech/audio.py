"""WAV upload → validated mono float32 at SAMPLE_RATE, and the frame clock shared by every feature.

The header is checked before any sample is decoded, so a bad or oversized upload costs
microseconds, and every rejection is an ``InvalidAudio`` / ``OverLimit`` whose message says what
to change. Decoding goes through libsndfile (soundfile); resampling uses soxr.
"""

from __future__ import annotations

import io
import math
import mmap
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import soundfile as sf
import soxr

from app.errors import InvalidAudio, OverLimit
from app.speech.wav_header import check_magic, normalise_wav

FPS = 20  # model frame rate (paper, Section III.B)
SAMPLE_RATE = 16000  # internal sample rate of every feature
HOP = SAMPLE_RATE // FPS  # 800 samples between frame centres

MIN_DURATION = 1 / FPS  # one model frame: anything shorter would be a motion of one made-up frame
MIN_SAMPLE_RATE = 8000
MAX_SAMPLE_RATE = 96000
MAX_CHANNELS = 8
WAV_CONTAINERS = frozenset({"WAV", "WAVEX", "RF64"})
# Linear PCM, float and the two G.711 companded codecs: what libsndfile decodes losslessly and fast. ADPCM and
# GSM 6.10 stay refused (with how to convert): their decoders are where libsndfile's memory-safety bugs have
# been, and this endpoint reads uploads from anyone.
SUPPORTED_SUBTYPES = frozenset({"PCM_U8", "PCM_16", "PCM_24", "PCM_32", "FLOAT", "DOUBLE", "ULAW", "ALAW"})
_FLOAT_SUBTYPES = frozenset({"FLOAT", "DOUBLE"})
# Float audio is full scale at ±1; louder than 60 dB over that is not a recording but garbage (1e19 overflows
# the power spectrum), while clipped or unnormalised exports stay far below it.
MAX_FLOAT_PEAK = 1000.0
# How libsndfile hands each codec over fastest: (numpy dtype, factor to full scale ±1).
_READ_AS: dict[str, tuple[str, float]] = {
    "PCM_U8": ("int16", 2.0**-15), "PCM_16": ("int16", 2.0**-15), "ULAW": ("int16", 2.0**-15),
    "ALAW": ("int16", 2.0**-15), "PCM_24": ("int32", 2.0**-31), "PCM_32": ("int32", 2.0**-31),
}
_CONVERT = "convert it to 16-bit PCM WAV, e.g. `ffmpeg -i in.wav -c:a pcm_s16le out.wav`"


@dataclass(frozen=True)
class WavInfo:
    """What the header says, checked against the service's limits."""

    sample_rate: int
    channels: int
    frames: int
    subtype: str
    duration: float  # seconds


@dataclass(frozen=True)
class Audio:
    """Decoded speech: mono float32 at SAMPLE_RATE; ``duration`` is that of the original file."""

    samples: np.ndarray  # (n,) float32
    sample_rate: int
    duration: float


def frame_count(duration: float, fps: int = FPS) -> int:
    """Frames for ``duration`` seconds: ceil(duration × fps), frame i centred at i / fps.

    Rounded to 1e-6 frame first so float noise (1.1 × 20 = 22.000000000000004) does not add a
    frame; one sample at 96 kHz is 2e-4 frame, so a real extra sample still counts.
    """
    if duration < 0 or not math.isfinite(duration):
        raise ValueError(f"duration must be a finite number ≥ 0, got {duration!r}")
    return math.ceil(round(duration * fps, 6))


MAGIC_BYTES = 64 * 1024  # enough of a mapped file to tell what it is (bytes of it, with bytes' methods)


def probe_wav(data: bytes | Path, *, max_duration: float | None = None) -> WavInfo:
    """Validate a WAV's header (container, codec, rate, channels, length, limit) without decoding it.

    A file is mapped, not read: a job's item of hundreds of megabytes is probed without holding it (its chunks
    are walked in the mapping, and libsndfile opens the file itself unless its layout had to be rewritten).
    """
    if isinstance(data, (bytes, bytearray, memoryview)):
        return _probe(bytes(data), max_duration)[0]
    try:
        with open(data, "rb") as file:
            if os.fstat(file.fileno()).st_size == 0:
                return _probe(b"", max_duration)[0]
            with mmap.mmap(file.fileno(), 0, access=mmap.ACCESS_READ) as mapped:
                return _probe(mapped, max_duration, path=Path(data))[0]  # type: ignore[arg-type]
    except OSError as exc:
        raise InvalidAudio(f"The audio file {data} could not be read ({exc.strerror}); check the path.") from exc


def _probe(blob: bytes, max_duration: float | None, path: Path | None = None) -> tuple[WavInfo, bytes]:
    """(header facts, the bytes to decode): a streamed or oddly laid out file comes back rewritten.
    ``path``: the file ``blob`` maps, for libsndfile to open when the layout needs no rewriting."""
    check_magic(blob if path is None else blob[:MAGIC_BYTES])  # what a file is shows in its first bytes
    original, blob = blob, normalise_wav(blob)
    try:
        try:
            handle = sf.SoundFile(path) if path is not None and blob is original else sf.SoundFile(io.BytesIO(blob))
        except sf.LibsndfileError:
            # A damaged metadata chunk (a LIST/INFO item that overruns its list) stops libsndfile even though
            # the format and the samples are sound: read those alone.
            rewritten = normalise_wav(original, canonical=True)
            if rewritten == blob:
                raise
            blob, handle = rewritten, sf.SoundFile(io.BytesIO(rewritten))
        with handle:
            container, subtype = handle.format, handle.subtype
            rate, channels, frames = handle.samplerate, handle.channels, handle.frames
    except sf.LibsndfileError as exc:
        raise InvalidAudio(
            f"The WAV header is damaged or uses an unsupported layout (libsndfile: {exc.error_string.rstrip('.')}); "
            f"re-export the file, e.g. `ffmpeg -i in.wav -c:a pcm_s16le out.wav`.",
            reason="unreadable-header",
        ) from exc
    except (sf.SoundFileError, RuntimeError, ValueError) as exc:
        raise InvalidAudio(f"The WAV file could not be opened ({exc}); {_CONVERT}.", reason="unreadable-header") from exc

    if container not in WAV_CONTAINERS:
        raise InvalidAudio(f"The file is {container}, not WAV; {_CONVERT}.", reason="not-wav", container=container)
    if subtype not in SUPPORTED_SUBTYPES:
        raise InvalidAudio(
            f"The WAV codec {subtype} is not supported (use PCM 8/16/24/32-bit, 32/64-bit float, µ-law or A-law); "
            f"{_CONVERT}.",
            reason="unsupported-codec",
            subtype=subtype,
        )
    if not MIN_SAMPLE_RATE <= rate <= MAX_SAMPLE_RATE:
        raise InvalidAudio(
            f"The sample rate is {rate} Hz; it must be between {MIN_SAMPLE_RATE} and {MAX_SAMPLE_RATE} Hz. "
            f"Resample it, e.g. `ffmpeg -i in.wav -ar 16000 out.wav`.",
            reason="sample-rate",
            sample_rate=rate,
        )
    if not 1 <= channels <= MAX_CHANNELS:
        raise InvalidAudio(
            f"The file has {channels} channels; at most {MAX_CHANNELS} are accepted. "
            f"Mix it down, e.g. `ffmpeg -i in.wav -ac 1 out.wav`.",
            reason="channels",
            channels=channels,
        )
    if frames <= 0:
        raise InvalidAudio("The WAV file contains no audio samples; upload a recording of the speech.", reason="empty")
    duration = frames / rate
    if duration < MIN_DURATION:
        raise InvalidAudio(
            f"The audio is {duration * 1000:.2f} ms long; the shortest the model can use is one frame, "
            f"{MIN_DURATION * 1000:g} ms. Send a longer recording.",
            reason="too-short",
            duration=duration,
        )
    if max_duration is not None and duration > max_duration:
        raise OverLimit(
            f"The audio is {duration:.2f} s long; the limit is {max_duration:g} s. "
            f"Send a shorter clip, e.g. `ffmpeg -i in.wav -t {max_duration:g} out.wav`, or split it.",
            limit=max_duration,
            duration=duration,
        )
    return WavInfo(sample_rate=rate, channels=channels, frames=frames, subtype=subtype, duration=duration), blob


def decode_wav(data: bytes | Path, *, max_duration: float | None = None) -> Audio:
    """Validate, decode, downmix (mean of channels) and resample a WAV to mono float32 at SAMPLE_RATE."""
    info, blob = _probe(_read_bytes(data), max_duration)
    # libsndfile's own int → float conversion is ~20x slower than reading integers and scaling here.
    read_as, scale = _READ_AS.get(info.subtype, ("float32", 1.0))
    try:
        samples, _ = sf.read(io.BytesIO(blob), dtype=read_as, always_2d=True)
    except (sf.SoundFileError, RuntimeError, ValueError) as exc:
        raise InvalidAudio(
            f"The WAV samples could not be decoded ({exc}); the file may be damaged: re-export it, "
            f"e.g. `ffmpeg -i in.wav -c:a pcm_s16le out.wav`.",
            reason="corrupt-data",
        ) from exc
    if samples.shape[0] == 0:
        raise InvalidAudio("The WAV file contains no audio samples; upload a recording of the speech.", reason="empty")
    # Integer codecs cannot hold NaN/inf or values past full scale; only float files need the (cheap) scan.
    if info.subtype in _FLOAT_SUBTYPES:
        if not np.isfinite(samples).all():
            raise InvalidAudio(
                "The float WAV contains NaN or infinite sample values; re-export it from the source, "
                "e.g. as 16-bit PCM: `ffmpeg -i in.wav -c:a pcm_s16le out.wav`.",
                reason="non-finite",
            )
        peak = float(np.abs(samples).max())
        if peak > MAX_FLOAT_PEAK:
            raise InvalidAudio(
                f"The float WAV has samples up to {peak:.3g}; float audio is full scale at ±1 and this file is "
                f"over ±{MAX_FLOAT_PEAK:g}. Normalise it, e.g. `ffmpeg -i in.wav -af loudnorm -c:a pcm_s16le out.wav`.",
                reason="out-of-range",
                peak=peak,
            )
    mono = downmix(samples, scale)
    if info.sample_rate != SAMPLE_RATE:
        mono = soxr.resample(mono, info.sample_rate, SAMPLE_RATE, quality="HQ")
    # The decoded length, not the header's (they agree once normalise_wav has fixed streamed lengths).
    duration = samples.shape[0] / info.sample_rate
    return Audio(samples=np.ascontiguousarray(mono, dtype=np.float32), sample_rate=SAMPLE_RATE, duration=duration)


# A mean of the channels with under 1/100 of their energy (-20 dB) has cancelled: one channel is the other
# inverted (a miswired microphone or balanced cable), where two microphones' channels lose 3 dB at most.
CANCELLED_ENERGY = 0.01
# Below about -80 dBFS a recording is silence, whose mean needs no rescue.
SILENT_ENERGY = 1e-8
ENERGY_STRIDE = 8


def downmix(samples: np.ndarray, scale: float) -> np.ndarray:
    """(n, channels) → (n,) float32 mean of the channels, times ``scale`` (integer full scale → ±1).

    Where the mean cancels (CANCELLED_ENERGY), the channels that run opposite to the first loud one are inverted
    first, so a polarity-inverted stereo file gives its speech and not silence. Summing columns beats
    mean(axis=1), which is slow on rows of 2 to 8 values.
    """
    mono = _channel_sum(samples, np.ones(samples.shape[1], np.float32))
    if samples.shape[1] > 1 and len(samples):
        # Energies from every 8th sample: a cancelled mean is 20 dB and more below, so an estimate decides it.
        picked, mixed_picked = samples[::ENERGY_STRIDE], mono[::ENERGY_STRIDE]
        columns = [picked[:, c].astype(np.float32) for c in range(samples.shape[1])]
        energy = np.array([float(np.dot(c, c)) for c in columns]) / len(picked) * scale * scale
        mixed = float(np.dot(mixed_picked, mixed_picked)) / len(picked) * (scale / samples.shape[1]) ** 2
        if energy.mean() > SILENT_ENERGY and mixed < CANCELLED_ENERGY * energy.mean():
            # The first loud channel keeps its polarity: a fixed choice, so live chunks all choose as the file does.
            reference = columns[int(np.argmax(energy >= energy.max() / 2))]
            signs = np.array([-1.0 if float(np.dot(c, reference)) < 0 else 1.0 for c in columns], np.float32)
            mono = _channel_sum(samples, signs)
    factor = scale / samples.shape[1]
    if factor != 1.0:
        mono *= np.float32(factor)
    return mono


def _channel_sum(samples: np.ndarray, signs: np.ndarray) -> np.ndarray:
    """Σ sign_c × channel c as float32, channel by channel (in the order the plain mean has always added them)."""
    mono = samples[:, 0].astype(np.float32)
    if signs[0] < 0:
        mono = -mono
    for channel in range(1, samples.shape[1]):
        if signs[channel] < 0:
            mono -= samples[:, channel]
        else:
            mono += samples[:, channel]
    return mono


def _read_bytes(data: bytes | bytearray | memoryview | Path | str) -> bytes:
    if isinstance(data, (bytes, bytearray, memoryview)):
        return bytes(data)
    try:
        return Path(data).read_bytes()
    except OSError as exc:
        raise InvalidAudio(f"The audio file {data} could not be read ({exc.strerror}); check the path.") from exc


