"""WAV upload → validated mono float32 at SAMPLE_RATE, and the frame clock shared by every feature.

The header is checked before any sample is decoded, so a bad or oversized upload costs
microseconds, and every rejection is an ``InvalidAudio`` / ``OverLimit`` whose message says what
to change. Decoding goes through libsndfile (soundfile); resampling uses soxr.
"""

from __future__ import annotations

import io
import math
import struct
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import soundfile as sf
import soxr

from app.errors import InvalidAudio, OverLimit

FPS = 20  # model frame rate (paper, Section III.B)
SAMPLE_RATE = 16000  # internal sample rate of every feature
HOP = SAMPLE_RATE // FPS  # 800 samples between frame centres

MIN_SAMPLE_RATE = 8000
MAX_SAMPLE_RATE = 96000
MAX_CHANNELS = 8
WAV_CONTAINERS = frozenset({"WAV", "WAVEX", "RF64"})
# Linear PCM, float and the two G.711 companded codecs: what libsndfile decodes losslessly and fast.
SUPPORTED_SUBTYPES = frozenset({"PCM_U8", "PCM_16", "PCM_24", "PCM_32", "FLOAT", "DOUBLE", "ULAW", "ALAW"})
_FLOAT_SUBTYPES = frozenset({"FLOAT", "DOUBLE"})
# How libsndfile hands each codec over fastest: (numpy dtype, factor to full scale ±1).
_READ_AS: dict[str, tuple[str, float]] = {
    "PCM_U8": ("int16", 2.0**-15), "PCM_16": ("int16", 2.0**-15), "ULAW": ("int16", 2.0**-15),
    "ALAW": ("int16", 2.0**-15), "PCM_24": ("int32", 2.0**-31), "PCM_32": ("int32", 2.0**-31),
}
# Writers that stream (ffmpeg to a pipe, some recorders) leave these sizes for "unknown length".
_UNKNOWN_SIZES = frozenset({0, 0xFFFFFFFF})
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


def probe_wav(data: bytes | Path, *, max_duration: float | None = None) -> WavInfo:
    """Validate a WAV's header (container, codec, rate, channels, length, limit) without decoding it."""
    blob = _read_bytes(data)
    _check_magic(blob)
    _check_not_truncated(blob)
    try:
        with sf.SoundFile(io.BytesIO(blob)) as handle:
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
    if max_duration is not None and duration > max_duration:
        raise OverLimit(
            f"The audio is {duration:.2f} s long; the limit is {max_duration:g} s. "
            f"Send a shorter clip, e.g. `ffmpeg -i in.wav -t {max_duration:g} out.wav`, or split it.",
            limit=max_duration,
            duration=duration,
        )
    return WavInfo(sample_rate=rate, channels=channels, frames=frames, subtype=subtype, duration=duration)


def decode_wav(data: bytes | Path, *, max_duration: float | None = None) -> Audio:
    """Validate, decode, downmix (mean of channels) and resample a WAV to mono float32 at SAMPLE_RATE."""
    blob = _read_bytes(data)
    info = probe_wav(blob, max_duration=max_duration)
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
    # Integer codecs cannot hold NaN/inf; only float files need the (cheap) scan.
    if info.subtype in _FLOAT_SUBTYPES and not np.isfinite(samples).all():
        raise InvalidAudio(
            "The float WAV contains NaN or infinite sample values; re-export it from the source, "
            "e.g. as 16-bit PCM: `ffmpeg -i in.wav -c:a pcm_s16le out.wav`.",
            reason="non-finite",
        )
    mono = _downmix(samples, scale)
    if info.sample_rate != SAMPLE_RATE:
        mono = soxr.resample(mono, info.sample_rate, SAMPLE_RATE, quality="HQ")
    # The decoded length, not the header's: they differ only for unknown-length (streamed) headers.
    duration = samples.shape[0] / info.sample_rate
    return Audio(samples=np.ascontiguousarray(mono, dtype=np.float32), sample_rate=SAMPLE_RATE, duration=duration)


def _downmix(samples: np.ndarray, scale: float) -> np.ndarray:
    """(n, channels) → (n,) float32 mean of the channels, times ``scale`` (integer full scale → ±1).

    Summing columns beats mean(axis=1), which is slow on rows of 2 to 8 values.
    """
    mono = samples[:, 0].astype(np.float32)
    for channel in range(1, samples.shape[1]):
        mono += samples[:, channel]
    factor = scale / samples.shape[1]
    if factor != 1.0:
        mono *= np.float32(factor)
    return mono


def _read_bytes(data: bytes | bytearray | memoryview | Path | str) -> bytes:
    if isinstance(data, (bytes, bytearray, memoryview)):
        return bytes(data)
    try:
        return Path(data).read_bytes()
    except OSError as exc:
        raise InvalidAudio(f"The audio file {data} could not be read ({exc.strerror}); check the path.") from exc


# (signature test, what it looks like, extension for the ffmpeg hint)
_SIGNATURES: tuple[tuple[Callable[[bytes], bool], str, str], ...] = (
    (lambda b: b.startswith(b"ID3") or (len(b) > 1 and b[0] == 0xFF and b[1] & 0xF6 in (0xF2, 0xF4, 0xF6)), "MP3", "mp3"),
    (lambda b: len(b) > 1 and b[0] == 0xFF and b[1] & 0xF6 == 0xF0, "AAC", "aac"),
    (lambda b: b.startswith(b"fLaC"), "FLAC", "flac"),
    (lambda b: b.startswith(b"OggS"), "Ogg (Vorbis or Opus)", "ogg"),
    (lambda b: b[4:8] == b"ftyp", "MP4/M4A", "m4a"),
    (lambda b: b.startswith(b"\x1a\x45\xdf\xa3"), "WebM/Matroska", "webm"),
    (lambda b: b.startswith(b"FORM") and b[8:12] in (b"AIFF", b"AIFC"), "AIFF", "aiff"),
    (lambda b: b.startswith(b".snd"), "Sun AU", "au"),
    (lambda b: b.startswith(b"caff"), "CAF", "caf"),
    (lambda b: b.startswith(b"#!AMR"), "AMR", "amr"),
    (lambda b: b.startswith(b"RIFF") and b[8:12] != b"WAVE", "a RIFF file that is not WAVE (e.g. AVI or WebP)", "avi"),
)


def _check_magic(blob: bytes) -> None:
    """Reject anything that is not RIFF/RIFX/RF64 + WAVE, naming what it looks like instead."""
    if not blob:
        raise InvalidAudio("The upload is empty; send a WAV file with the speech.", reason="empty")
    if blob[:4] in (b"RIFF", b"RIFX", b"RF64") and blob[8:12] == b"WAVE":
        return
    if len(blob) < 12 and blob[:4] in (b"RIFF", b"RIFX", b"RF64"):
        raise InvalidAudio(
            f"The WAV file is truncated ({len(blob)} bytes, shorter than a WAV header); upload the complete file.",
            reason="truncated",
        )
    start = _printable(blob[:4])
    for test, kind, ext in _SIGNATURES:
        if test(blob):
            raise InvalidAudio(
                f"The upload is not a WAV file (it starts with '{start}', which looks like {kind}); "
                f"convert it to WAV, e.g. `ffmpeg -i in.{ext} out.wav`.",
                reason="not-wav",
                detected=kind,
            )
    head = blob[:512]
    try:
        text = head.decode("utf-8")
    except UnicodeDecodeError:
        text = ""
    if text and all(ch.isprintable() or ch.isspace() for ch in text.rstrip("\x00")):
        hint = " (a transcript belongs in the transcript field)" if text.lstrip()[:1] in ("{", "[") else ""
        raise InvalidAudio(
            f"The upload is text, not a WAV file (it starts with '{start}'){hint}; "
            f"send the speech as a WAV file, e.g. `ffmpeg -i in.mp3 out.wav`.",
            reason="not-wav",
            detected="text",
        )
    raise InvalidAudio(
        f"The upload is not a WAV file (it starts with '{start}', not 'RIFF…WAVE'); "
        f"convert it to WAV, e.g. `ffmpeg -i in.mp3 out.wav`.",
        reason="not-wav",
    )


def _printable(head: bytes) -> str:
    return "".join(chr(c) if 32 <= c < 127 else f"\\x{c:02x}" for c in head)


def _data_chunk(blob: bytes) -> tuple[int, int] | None:
    """(declared size, bytes present) of the 'data' chunk, walking the RIFF chunks; None if not reached."""
    endian = ">" if blob[:4] == b"RIFX" else "<"
    data_size_64: int | None = None
    offset = 12
    while offset + 8 <= len(blob):
        chunk_id = blob[offset : offset + 4]
        (size,) = struct.unpack_from(endian + "I", blob, offset + 4)
        if chunk_id == b"ds64" and offset + 24 <= len(blob):
            # RF64: the real 64-bit sizes live here; the 32-bit fields say 0xFFFFFFFF.
            (data_size_64,) = struct.unpack_from("<Q", blob, offset + 16)
        if chunk_id == b"data":
            if size == 0xFFFFFFFF and data_size_64 is not None:
                size = data_size_64
            return size, len(blob) - (offset + 8)
        offset += 8 + size + (size & 1)  # chunks are padded to an even length
    return None  # libsndfile reports the header problem in probe_wav


def _check_not_truncated(blob: bytes) -> None:
    """Reject a file shorter than its header declares, or one whose header declares no samples.

    libsndfile silently clamps a cut-off data chunk, so an interrupted upload would otherwise be
    accepted as shorter speech. 0xFFFFFFFF (unknown length, streamed writers) passes.
    """
    chunk = _data_chunk(blob)
    if chunk is None:
        return
    size, present = chunk
    if size == 0 and present > 0:
        raise InvalidAudio(
            f"The WAV header declares no samples although {present} bytes follow it (a streaming tool left the "
            f"length unset); rewrite the file, e.g. `ffmpeg -i in.wav -c:a pcm_s16le out.wav`.",
            reason="unknown-length",
        )
    if size not in _UNKNOWN_SIZES and present < size:
        raise InvalidAudio(
            f"The WAV file is truncated: its header declares {size} bytes of samples but only {present} "
            f"are present; upload the complete file.",
            reason="truncated",
            declared_bytes=size,
            present_bytes=present,
        )
