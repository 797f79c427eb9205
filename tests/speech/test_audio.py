"""WAV validation and decoding: every codec, layout and rate in, mono float32 at 16 kHz out."""

from __future__ import annotations

import base64
import io
import struct
from pathlib import Path

import numpy as np
import pytest
import soundfile as sf

from app.errors import InvalidAudio, OverLimit
from app.speech.audio import FPS, HOP, SAMPLE_RATE, Audio, WavInfo, decode_wav, frame_count, probe_wav
from tests.speech.conftest import MakeWav, peak_frequency, tone, wav_bytes

LINEAR_SUBTYPES = ["PCM_U8", "PCM_16", "PCM_24", "PCM_32", "FLOAT", "DOUBLE"]
# Worst-case error of each codec on a 0.5-amplitude sine (8-bit and G.711 are coarse).
TOLERANCE = {"PCM_U8": 1e-2, "ULAW": 2e-2, "ALAW": 2e-2, "PCM_16": 1e-4, "PCM_24": 1e-6, "PCM_32": 1e-6,
             "FLOAT": 1e-6, "DOUBLE": 1e-6}


def test_constants_agree_with_the_contract() -> None:
    assert (FPS, SAMPLE_RATE, HOP) == (20, 16000, 800)


@pytest.mark.parametrize("container", ["WAV", "WAVEX", "RF64"])
@pytest.mark.parametrize("subtype", [*LINEAR_SUBTYPES, "ULAW", "ALAW"])
def test_decode_wav_every_codec_and_container_gives_the_samples(make_wav: MakeWav, container: str, subtype: str) -> None:
    audio = decode_wav(make_wav(seconds=0.5, subtype=subtype, container=container))
    assert audio.sample_rate == SAMPLE_RATE and audio.samples.dtype == np.float32 and audio.samples.ndim == 1
    assert audio.duration == 0.5 and len(audio.samples) == 8000
    assert np.max(np.abs(audio.samples - tone(440.0, 0.5, SAMPLE_RATE))) < TOLERANCE[subtype]


def test_decode_wav_reads_big_endian_rifx(make_wav: MakeWav) -> None:
    data = make_wav(seconds=0.25, subtype="PCM_24", endian="BIG")
    assert data[:4] == b"RIFX"
    assert np.max(np.abs(decode_wav(data).samples - tone(440.0, 0.25, SAMPLE_RATE))) < 1e-6


@pytest.mark.parametrize("channels", range(1, 9))
def test_decode_wav_downmixes_channels_by_their_mean(channels: int) -> None:
    gains = 0.1 * np.arange(1, channels + 1)  # channel c carries the tone at gain 0.1 (c + 1)
    data = wav_bytes(tone(440.0, 0.25, SAMPLE_RATE, 1.0)[:, None] * gains, SAMPLE_RATE, subtype="FLOAT")
    assert sf.info(io.BytesIO(data)).channels == channels
    expected = tone(440.0, 0.25, SAMPLE_RATE, float(gains.mean()))
    np.testing.assert_allclose(decode_wav(data).samples, expected, atol=1e-6)


@pytest.mark.parametrize("layout", [(1, -1), (-1, 1), (1, -1, 0.5, -0.5)])
def test_decode_wav_polarity_inverted_channels_give_the_speech_not_silence(layout: tuple[float, ...]) -> None:
    """A miswired microphone or balanced cable records one channel inverted: the plain mean is digital silence."""
    left = tone(440.0, 0.25, SAMPLE_RATE)
    gains = np.array(layout)
    audio = decode_wav(wav_bytes(left[:, None] * gains, SAMPLE_RATE))
    expected = left * np.abs(gains).mean() * np.sign(gains[0])  # the first loud channel's polarity
    np.testing.assert_allclose(audio.samples, expected, atol=1e-4)


def test_decode_wav_two_microphones_and_silence_keep_the_plain_mean() -> None:
    rng = np.random.default_rng(0)
    a, b = 0.3 * rng.standard_normal(4000), 0.3 * rng.standard_normal(4000)  # uncorrelated: the mean loses 3 dB
    two = decode_wav(wav_bytes(np.stack([a, b], axis=1), SAMPLE_RATE, subtype="FLOAT")).samples
    np.testing.assert_allclose(two, (a + b) / 2, atol=1e-6)
    hiss = 1e-5 * rng.standard_normal(4000)  # -100 dBFS, one channel inverted: silence either way
    quiet = decode_wav(wav_bytes(np.stack([hiss, -hiss], axis=1), SAMPLE_RATE, subtype="FLOAT")).samples
    assert np.max(np.abs(quiet)) < 1e-9


@pytest.mark.parametrize("rate", [8000, 11025, 22050, 32000, 44100, 48000, 88200, 96000])
def test_decode_wav_resamples_keeping_duration_and_pitch(make_wav: MakeWav, rate: int) -> None:
    audio = decode_wav(make_wav(seconds=1.0, rate=rate, channels=2))
    assert audio.duration == pytest.approx(1.0, abs=1 / rate)
    assert abs(len(audio.samples) - SAMPLE_RATE) <= 1
    assert peak_frequency(audio.samples, SAMPLE_RATE) == pytest.approx(440.0, abs=0.5)
    # Level is kept too: a 0.5 sine has RMS 0.354 (edges lose a little to the filter transient).
    assert np.sqrt(np.mean(audio.samples[800:-800] ** 2)) == pytest.approx(0.5 / np.sqrt(2), rel=1e-2)


def test_decode_wav_filters_content_above_the_new_nyquist() -> None:
    # A 12 kHz tone at 96 kHz would alias to 4 kHz with naive decimation; soxr must remove it.
    data = wav_bytes(tone(12000.0, 0.5, 96000) + tone(440.0, 0.5, 96000, 0.1), 96000, subtype="FLOAT")
    samples = decode_wav(data).samples
    spectrum = np.abs(np.fft.rfft(samples * np.hanning(len(samples))))
    freqs = np.fft.rfftfreq(len(samples), 1 / SAMPLE_RATE)
    near_alias = spectrum[(freqs > 3900) & (freqs < 4100)].max()
    assert 20 * np.log10(near_alias / spectrum.max()) < -80  # dB below the 440 Hz tone


def test_decode_wav_accepts_a_path(tmp_path: Path, make_wav: MakeWav) -> None:
    path = tmp_path / "speech.wav"
    path.write_bytes(make_wav(seconds=0.3, rate=44100))
    audio = decode_wav(path)
    assert isinstance(audio, Audio) and audio.duration == pytest.approx(0.3, abs=1e-4)


def test_decode_wav_missing_path_is_invalid_audio(tmp_path: Path) -> None:
    with pytest.raises(InvalidAudio, match="could not be read"):
        decode_wav(tmp_path / "nope.wav")


def test_decode_wav_all_silence_is_valid() -> None:
    audio = decode_wav(wav_bytes(np.zeros(1600), SAMPLE_RATE))
    assert audio.duration == 0.1 and not audio.samples.any()


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
@pytest.mark.parametrize("subtype", ["FLOAT", "DOUBLE"])
def test_decode_wav_rejects_non_finite_floats(bad: float, subtype: str) -> None:
    samples = tone(440.0, 0.1, SAMPLE_RATE)
    samples[100] = bad
    with pytest.raises(InvalidAudio, match="NaN or infinite") as caught:
        decode_wav(wav_bytes(samples, SAMPLE_RATE, subtype=subtype))
    assert caught.value.extra["reason"] == "non-finite"


def test_probe_wav_reports_the_header(make_wav: MakeWav) -> None:
    info = probe_wav(make_wav(seconds=1.5, rate=48000, channels=2, subtype="PCM_24"))
    assert info == WavInfo(sample_rate=48000, channels=2, frames=72000, subtype="PCM_24", duration=1.5)


def test_probe_wav_accepts_unknown_length_headers(make_wav: MakeWav) -> None:
    # Streaming writers (ffmpeg to a pipe) leave 0xFFFFFFFF as the RIFF and data sizes.
    data = bytearray(make_wav(seconds=0.2))
    data[4:8] = struct.pack("<I", 0xFFFFFFFF)
    data[40:44] = struct.pack("<I", 0xFFFFFFFF)
    assert data[36:40] == b"data"
    assert decode_wav(bytes(data)).duration == pytest.approx(0.2)


def test_decode_wav_reads_a_zero_length_header_to_the_end_of_the_file(make_wav: MakeWav) -> None:
    # Some streaming recorders leave 0 as the data size; with nothing chunk-like behind it, the rest is samples.
    data = bytearray(make_wav(seconds=0.2))
    data[40:44] = struct.pack("<I", 0)
    assert decode_wav(bytes(data)).duration == pytest.approx(0.2)


# --- rejections: every one typed, with a message that says what to do ---------------------------------------

NOT_WAV = {
    "mp3 with ID3 tag": (b"ID3\x04\x00\x00\x00\x00\x00\x21" + bytes(200), "MP3"),
    "mp3 frame sync": (b"\xff\xfb\x90\x64" + bytes(200), "MP3"),
    "flac": (b"fLaC\x00\x00\x00\x22" + bytes(100), "FLAC"),
    "ogg": (b"OggS\x00\x02" + bytes(100), "Ogg"),
    "m4a": (b"\x00\x00\x00\x20ftypM4A " + bytes(100), "MP4"),
    "webm": (b"\x1a\x45\xdf\xa3" + bytes(100), "WebM"),
    "aiff": (b"FORM\x00\x00\x10\x00AIFF" + bytes(100), "AIFF"),
    "riff avi": (b"RIFF\x00\x10\x00\x00AVI LIST" + bytes(100), "not WAVE"),
    "binary junk": (bytes(range(256)), "not a WAV file"),
}


@pytest.mark.parametrize("name", NOT_WAV)
def test_probe_wav_names_what_a_non_wav_upload_looks_like(name: str) -> None:
    data, looks_like = NOT_WAV[name]
    with pytest.raises(InvalidAudio, match=looks_like) as caught:
        probe_wav(data)
    assert "ffmpeg" in caught.value.detail and caught.value.extra["reason"] == "not-wav"


def test_probe_wav_mp3_message_is_actionable() -> None:
    with pytest.raises(InvalidAudio) as caught:
        probe_wav(NOT_WAV["mp3 with ID3 tag"][0])
    assert caught.value.detail == (
        "The upload is not a WAV file (it starts with 'ID3\\x04', which looks like MP3); "
        "convert it to WAV, e.g. `ffmpeg -i in.mp3 out.wav`."
    )
    assert caught.value.status == 422 and caught.value.code == "invalid-audio"


@pytest.mark.parametrize("text", [b"hello, this is not audio\n", b'[{"word": "hi", "start": 0, "end": 0.5}]'])
def test_probe_wav_rejects_text(text: bytes) -> None:
    with pytest.raises(InvalidAudio, match="is text, not a WAV file"):
        probe_wav(text)


def test_probe_wav_headerless_pcm_starting_in_silence_is_not_called_text() -> None:
    raw = bytes(2000) + np.arange(-2000, 2000, dtype="<i2").tobytes()  # TTS raw output: silence, then speech
    with pytest.raises(InvalidAudio, match="for raw PCM samples without a header, `sox -t raw -r 16000"):
        probe_wav(raw)


def test_probe_wav_points_json_to_the_transcript_field() -> None:
    with pytest.raises(InvalidAudio, match="transcript field"):
        probe_wav(b'{"words": []}')
    with pytest.raises(InvalidAudio, match="is text, not a WAV file .*transcript field"):
        probe_wav(b'\xef\xbb\xbf[{"word": "hi", "start": 0, "end": 0.5}]')  # with a UTF-8 mark, as Notepad saves
    with pytest.raises(InvalidAudio, match="is text, not a WAV file"):  # the 512th byte inside a character
        probe_wav(("x" * 511 + "é" * 300).encode())


def test_probe_wav_says_a_base64_wav_is_base64() -> None:
    """What FileReader.readAsDataURL gives, or a part sent with Content-Transfer-Encoding: base64."""
    wav = io.BytesIO()
    sf.write(wav, np.zeros(1600), 16000, format="WAV")
    for blob in (base64.b64encode(wav.getvalue()), b"data:audio/wav;base64," + base64.b64encode(wav.getvalue())):
        with pytest.raises(InvalidAudio, match="WAV file encoded as base64 text") as caught:
            probe_wav(blob)
        assert caught.value.extra["detected"] == "base64"


def test_probe_wav_rejects_empty_upload() -> None:
    with pytest.raises(InvalidAudio, match="empty"):
        probe_wav(b"")


@pytest.mark.parametrize("keep", [4, 11])
def test_probe_wav_rejects_header_shorter_than_riff(make_wav: MakeWav, keep: int) -> None:
    with pytest.raises(InvalidAudio, match="truncated"):
        probe_wav(make_wav()[:keep])


@pytest.mark.parametrize("keep", [16, 20, 30, 36, 40])
def test_probe_wav_says_a_cut_header_is_truncated(make_wav: MakeWav, keep: int) -> None:
    with pytest.raises(InvalidAudio, match="truncated: it ends inside its header") as caught:
        probe_wav(make_wav()[:keep])
    assert caught.value.extra["reason"] == "truncated"


def test_probe_wav_maps_libsndfile_errors_on_a_bad_header(make_wav: MakeWav) -> None:
    data = bytearray(make_wav())
    data[34:36] = struct.pack("<H", 0)  # zero bits per sample: a complete layout libsndfile still refuses
    with pytest.raises(InvalidAudio, match="header is damaged") as caught:
        probe_wav(bytes(data))
    assert isinstance(caught.value.__cause__, sf.LibsndfileError)  # raise ... from
    assert "BytesIO" not in caught.value.detail  # no Python internals in the user's message


@pytest.mark.parametrize("container", ["WAV", "WAVEX", "RF64"])
def test_probe_wav_rejects_cut_off_sample_data(make_wav: MakeWav, container: str) -> None:
    data = make_wav(seconds=0.5, container=container)
    with pytest.raises(InvalidAudio, match="truncated: its header declares 16000 bytes") as caught:
        probe_wav(data[: len(data) - 1000])
    assert caught.value.extra["present_bytes"] == 15000


def test_probe_wav_rejects_zero_frames() -> None:
    with pytest.raises(InvalidAudio, match="no audio samples") as caught:
        probe_wav(wav_bytes(np.zeros((0, 1)), SAMPLE_RATE))
    assert caught.value.extra["reason"] == "empty"


def test_probe_wav_rejects_nine_channels() -> None:
    with pytest.raises(InvalidAudio, match="9 channels; at most 8") as caught:
        probe_wav(wav_bytes(np.zeros((160, 9)), SAMPLE_RATE))
    assert "-ac 1" in caught.value.detail and caught.value.extra["channels"] == 9


@pytest.mark.parametrize("rate", [4000, 7999, 96001, 192000])
def test_probe_wav_rejects_rates_outside_8_to_96_khz(rate: int) -> None:
    with pytest.raises(InvalidAudio, match=f"{rate} Hz; it must be between 8000 and 96000") as caught:
        probe_wav(wav_bytes(np.zeros(rate // 10), rate))
    assert "-ar 16000" in caught.value.detail


@pytest.mark.parametrize("subtype", ["IMA_ADPCM", "MS_ADPCM", "GSM610"])
def test_probe_wav_rejects_unsupported_codecs(subtype: str) -> None:
    with pytest.raises(InvalidAudio, match=f"codec {subtype} is not supported") as caught:
        probe_wav(wav_bytes(np.zeros(1600), 8000, subtype=subtype))
    assert "pcm_s16le" in caught.value.detail


def test_probe_wav_rejects_audio_over_the_limit(make_wav: MakeWav) -> None:
    with pytest.raises(OverLimit, match="3.00 s long; the limit is 2 s") as caught:
        probe_wav(make_wav(seconds=3.0, rate=8000), max_duration=2.0)
    assert caught.value.extra == {"limit": 2.0, "duration": 3.0}
    assert caught.value.status == 413 and "-t 2" in caught.value.detail


def test_decode_wav_applies_the_limit_before_decoding(make_wav: MakeWav) -> None:
    assert decode_wav(make_wav(seconds=2.0), max_duration=2.0).duration == 2.0  # at the limit is fine
    with pytest.raises(OverLimit):
        decode_wav(make_wav(seconds=2.05), max_duration=2.0)


def test_decode_wav_never_crashes_on_truncated_or_corrupt_bytes(make_wav: MakeWav) -> None:
    """Every prefix of a header and a few hundred random corruptions: an Audio or InvalidAudio, nothing else."""
    good = make_wav(seconds=0.05, rate=22050, channels=2, container="WAVEX")
    rng = np.random.default_rng(7)
    variants = [good[:cut] for cut in range(0, 120)]
    for _ in range(300):
        corrupt = bytearray(good)
        positions = rng.integers(0, 100, size=rng.integers(1, 6))  # the header region
        if rng.random() < 0.3:
            del corrupt[int(positions[0])]  # shift everything after it by a byte
        for position in positions:
            corrupt[position % len(corrupt)] = int(rng.integers(0, 256))
        variants.append(bytes(corrupt))
    outcomes = {"ok": 0, "invalid": 0}
    for data in variants:
        try:
            audio = decode_wav(data)
        except InvalidAudio as exc:
            assert exc.detail and exc.detail[0].isupper()
            outcomes["invalid"] += 1
        else:
            assert np.isfinite(audio.samples).all() and audio.duration > 0
            outcomes["ok"] += 1
    assert outcomes["invalid"] >= 120  # every proper prefix is rejected


@pytest.mark.parametrize(
    ("duration", "frames"),
    [(0.0, 0), (1e-4, 1), (0.05, 1), (0.0501, 2), (1.0, 20), (1.01, 21), (1.1, 22), (29.999, 600), (30.0, 600),
     (30.0 + 1 / 96000, 601), (600.0, 12000)],
)
def test_frame_count_is_ceil_of_duration_times_fps(duration: float, frames: int) -> None:
    assert frame_count(duration) == frames


def test_frame_count_other_rates_and_bad_input() -> None:
    assert frame_count(1.0, fps=60) == 60 and frame_count(0.51, fps=30) == 16
    with pytest.raises(ValueError):
        frame_count(-1.0)


def test_files_that_are_not_wav_are_named_for_what_they_are() -> None:
    """UTF-16 text (a Praat TextGrid) is not an MP3 frame, NIST SPHERE is not text, Wave64 is Wave64."""
    samples = np.zeros(1600, np.float32)
    for fmt, named in (("NIST", "NIST SPHERE"), ("W64", "Wave64")):
        buffer = io.BytesIO()
        sf.write(buffer, samples, 8000, format=fmt, subtype="PCM_16")
        with pytest.raises(InvalidAudio, match=named):
            probe_wav(buffer.getvalue())
    with pytest.raises(InvalidAudio, match="UTF-16 text.*transcript field"):
        probe_wav('File type = "ooTextFile"\n'.encode("utf-16"))


@pytest.mark.parametrize(("channels", "rate"), [(1, 0), (0, 16000), (1, 4_000_000_000)])
def test_a_header_with_no_rate_or_no_channels_is_called_damaged(channels: int, rate: int) -> None:
    blob = bytearray(wav_bytes(np.zeros(1600), 16000))
    struct.pack_into("<HI", blob, 22, channels, rate)  # the fmt chunk's channel count and sample rate
    with pytest.raises(InvalidAudio, match=f"{channels} channels at {rate} Hz.*damaged"):
        probe_wav(bytes(blob))
