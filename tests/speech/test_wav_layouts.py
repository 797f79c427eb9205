"""WAV layouts real writers produce: extra chunks, streamed lengths, missing pad bytes, truncation; sox when present."""

from __future__ import annotations

import shutil
import struct
import subprocess
from pathlib import Path

import numpy as np
import pytest

from app.errors import InvalidAudio
from app.speech.acoustic import audio_frames
from app.speech.audio import decode_wav, frame_count, probe_wav

RATE = 16000
PCM = (0.5 * np.sin(2 * np.pi * 220 * np.arange(RATE) / RATE) * 32767).astype("<i2").tobytes()  # 1 s


def chunk(cid: bytes, body: bytes, *, pad: bool = True) -> bytes:
    return cid + struct.pack("<I", len(body)) + body + (b"\0" if pad and len(body) % 2 else b"")


FMT = chunk(b"fmt ", struct.pack("<HHIIHH", 1, 1, RATE, RATE * 2, 2, 16))
INFO = chunk(b"LIST", b"INFO" + chunk(b"ISFT", b"Lavf60.16.100\0"))


def riff(body: bytes, size: int | None = None) -> bytes:
    return b"RIFF" + struct.pack("<I", len(body) + 4 if size is None else size) + b"WAVE" + body


def streamed(data_size: int, riff_size: int, samples: bytes = PCM) -> bytes:
    return riff(FMT + b"data" + struct.pack("<I", data_size) + samples, size=riff_size)


LAYOUTS = {
    "LIST/INFO before data": riff(FMT + INFO + chunk(b"data", PCM)),
    "bext, fact, cue after data": riff(chunk(b"bext", bytes(602)) + FMT + chunk(b"fact", struct.pack("<I", RATE))
                                       + chunk(b"data", PCM) + chunk(b"cue ", struct.pack("<I", 0)) + INFO),
    "id3 chunk at the end": riff(FMT + chunk(b"data", PCM) + chunk(b"id3 ", b"ID3\x03" + bytes(20))),
    "odd chunk with pad byte": riff(FMT + chunk(b"junk", b"abc") + chunk(b"data", PCM)),
    "odd chunk without pad byte": riff(FMT + chunk(b"junk", b"abc", pad=False) + chunk(b"data", PCM)),
    "data before fmt": riff(chunk(b"data", PCM) + FMT),
    "fmt written twice, the same": riff(FMT + FMT + chunk(b"data", PCM)),
    "an empty data chunk before the samples": riff(FMT + chunk(b"data", b"") + chunk(b"data", PCM)),
    "junk after the last chunk": riff(FMT + chunk(b"data", PCM)) + b"\x00\x01garbage",
    "ffmpeg to a pipe (0xFFFFFFFF)": streamed(0xFFFFFFFF, 0xFFFFFFFF),
    "sox / arecord to a pipe (0x7FFFF000)": streamed(0x7FFFF000, 0x7FFFF024),
    "zero data size": streamed(0, 0),
    "streamed, cut mid-sample": streamed(0xFFFFFFFF, 0xFFFFFFFF, PCM + b"\x01"),
    # ffmpeg -write_id3v2 1 to a pipe: the tag follows samples whose length the header could not give.
    "ffmpeg to a pipe, its id3 tag after the samples": streamed(0xFFFFFFFF, 0xFFFFFFFF,
                                                                PCM + chunk(b"id3 ", b"ID3\x04\x00" + bytes(995))),
    "zero data size, LIST and an odd bext after the samples": streamed(0, 0, PCM + INFO + chunk(b"bext", bytes(603))),
    # An INFO item size two short of its text, as a hand-patched ffmpeg header had it: libsndfile refuses it.
    "LIST/INFO with a wrong item size": riff(FMT + b"LIST)\x00\x00\x00INFOINAM\x06\x00\x00\x00Title\x00ISFT\r\x00\x00\x00"
                                             b"Lavf58.76.100\x00\x00\x00" + chunk(b"data", PCM)),
    # EBU BW64 (ITU-R BS.2088): RF64 under another name, with the real sizes in ds64.
    "BW64 with ds64": b"BW64" + struct.pack("<I", 0xFFFFFFFF) + b"WAVE"
                      + chunk(b"ds64", struct.pack("<QQQI", 36 + 28 + len(PCM), len(PCM), RATE, 0)) + FMT
                      + b"data" + struct.pack("<I", 0xFFFFFFFF) + PCM,
}


def test_a_missing_pad_byte_before_a_size_whose_low_byte_is_printable() -> None:
    """The data size's low byte is 0x42 ("B"): one byte on, "ataB" also looks like a chunk id, "data" one earlier wins."""
    samples = PCM[: 0x7C42]
    audio = decode_wav(riff(FMT + chunk(b"LIST", b"abc", pad=False) + chunk(b"data", samples)))
    assert audio.duration == pytest.approx(len(samples) / (2 * RATE))


@pytest.mark.parametrize("name", LAYOUTS)
def test_decode_wav_reads_real_writer_layouts(name: str) -> None:
    audio = decode_wav(LAYOUTS[name])
    assert audio.duration == pytest.approx(1.0)
    features = audio_frames(audio, "mfcc+prosody")
    assert features.shape == (frame_count(1.0), 28) and np.isfinite(features).all()
    assert np.sqrt(np.mean(audio.samples**2)) == pytest.approx(0.5 / np.sqrt(2), rel=0.02)


@pytest.mark.parametrize("name", [*LAYOUTS, "cut in the data", "FLAC", "empty"])
def test_a_file_is_probed_as_its_bytes_are(tmp_path: Path, name: str) -> None:
    """Jobs probe their items as files, mapped rather than read: the same facts, or the same refusal."""
    data = {"cut in the data": riff(FMT + chunk(b"data", PCM))[:-1000], "FLAC": b"fLaC\x00\x00\x00\x22" + bytes(64),
            "empty": b""}.get(name, LAYOUTS.get(name, b""))
    path = tmp_path / "item.wav"
    path.write_bytes(data)
    try:
        expected: object = probe_wav(data)
    except InvalidAudio as exc:
        expected = exc.detail
    try:
        found: object = probe_wav(path)
    except InvalidAudio as exc:
        found = exc.detail
    assert found == expected


def test_streamed_8_bit_samples_end_before_the_pad_byte_of_their_odd_length() -> None:
    fmt8 = chunk(b"fmt ", struct.pack("<HHIIHH", 1, 1, RATE, RATE, 1, 8))
    samples = bytes(range(1, 256)) * 63  # 16065 one-byte frames: odd, so a pad byte precedes the tag
    data = riff(fmt8 + b"data" + struct.pack("<I", 0xFFFFFFFF) + samples + b"\0" + chunk(b"id3 ", b"ID3\x04" + bytes(40)))
    assert probe_wav(data).frames == len(samples)


def test_streamed_samples_that_spell_a_chunk_id_stay_samples() -> None:
    """Sample bytes that read "LIST" with a size that does not end the file exactly are not a trailing chunk."""
    samples = PCM[:-16] + b"LIST" + struct.pack("<I", 100) + bytes(8)
    assert probe_wav(streamed(0xFFFFFFFF, 0xFFFFFFFF, samples)).frames == len(samples) // 2


def test_probe_wav_zero_data_size_followed_by_a_chunk_is_empty() -> None:
    with pytest.raises(InvalidAudio, match="no audio samples"):
        probe_wav(riff(FMT + chunk(b"data", b"") + INFO))


def test_probe_wav_streamed_length_with_data_before_fmt_is_truncated_header() -> None:
    with pytest.raises(InvalidAudio, match="ends inside its header"):
        probe_wav(riff(b"data" + struct.pack("<I", 0xFFFFFFFF) + PCM))


def test_probe_wav_cut_mid_sample_is_truncated() -> None:
    whole = riff(FMT + chunk(b"data", PCM))
    with pytest.raises(InvalidAudio, match="truncated: its header declares 32000 bytes") as caught:
        probe_wav(whole[: len(whole) // 2 + 1])
    assert caught.value.status == 422


def test_probe_wav_declared_partial_frame_is_tolerated() -> None:
    # A writer that counts a half sample frame in the length: short by less than one frame is not a cut.
    data = riff(FMT + b"data" + struct.pack("<I", len(PCM) + 1) + PCM)
    assert probe_wav(data).frames == RATE


def test_probe_wav_fmt_chunk_too_short_is_explained() -> None:
    with pytest.raises(InvalidAudio, match="'fmt ' chunk is 4 bytes"):
        probe_wav(riff(chunk(b"fmt ", bytes(4)) + chunk(b"data", PCM)))


def test_decode_wav_dc_offset_and_clipping_give_finite_features() -> None:
    loud = np.clip(4.0 * np.frombuffer(PCM, "<i2") / 32767 + 0.3, -1, 1)
    data = riff(FMT + chunk(b"data", (loud * 32767).astype("<i2").tobytes()))
    assert np.isfinite(audio_frames(decode_wav(data), "mel+prosody")).all()


SOX = shutil.which("sox")
SOX_CASES = {
    "u8": ["-b", "8", "-e", "unsigned"], "s24": ["-b", "24"], "s32": ["-b", "32"], "f32": ["-b", "32", "-e", "float"],
    "f64": ["-b", "64", "-e", "float"], "ulaw": ["-e", "u-law"], "alaw": ["-e", "a-law"], "rifx": ["-b", "16", "-B"],
    "6 channels 24-bit (extensible)": ["-b", "24", "-c", "6"], "11025 Hz": ["-b", "16", "-r", "11025"],
    "88200 Hz": ["-b", "16", "-r", "88200"],
}


@pytest.mark.skipif(SOX is None, reason="sox is not installed")
@pytest.mark.parametrize("name", SOX_CASES)
def test_decode_wav_reads_what_sox_writes(tmp_path: Path, name: str) -> None:
    path = tmp_path / "sox.wav"
    args = ["-r", "16000", "-c", "1", *SOX_CASES[name]]
    subprocess.run([SOX, "-n", *args, str(path), "synth", "0.3", "sine", "220"], check=True, capture_output=True)
    assert decode_wav(path).duration == pytest.approx(0.3, abs=1e-4)


@pytest.mark.skipif(SOX is None, reason="sox is not installed")
def test_decode_wav_reads_sox_written_to_a_pipe() -> None:
    piped = subprocess.run([SOX, "-n", "-r", "16000", "-c", "1", "-b", "16", "-t", "wav", "-", "synth", "0.3", "sine", "220"],
                           check=True, capture_output=True).stdout
    assert struct.unpack_from("<I", piped, 40)[0] == 0x7FFFF000  # sox's "unknown length"
    assert decode_wav(piped).duration == pytest.approx(0.3, abs=1e-4)


def _extensible(sub_tag: int) -> bytes:
    """A WAVE_FORMAT_EXTENSIBLE fmt chunk whose SubFormat GUID carries ``sub_tag``."""
    guid = struct.pack("<H", sub_tag) + bytes.fromhex("000000001000800000aa00389b71")
    return chunk(b"fmt ", struct.pack("<HHIIHHHHI", 0xFFFE, 1, RATE, RATE * 2, 2, 16, 22, 16, 4) + guid)


@pytest.mark.parametrize(("fmt", "named"), [
    (chunk(b"fmt ", struct.pack("<HHIIHHH", 0x55, 1, 22050, 16000, 1, 0, 12) + bytes(12)), "MPEG_LAYER_III"),
    (chunk(b"fmt ", struct.pack("<HHIIHHH", 0x1234, 1, RATE, RATE * 2, 2, 16, 0)), "with format tag 0x1234"),
    (_extensible(0x0011), "IMA_ADPCM"),
])
def test_codecs_outside_the_accepted_ones_are_refused_from_the_header_alone(
        fmt: bytes, named: str, monkeypatch: pytest.MonkeyPatch) -> None:
    """libsndfile never opens them: its MPEG decoder reads ahead at open, and its ADPCM ones have had bugs."""
    import app.speech.audio as audio

    def never(*args: object, **kwargs: object) -> None:
        raise AssertionError("libsndfile was asked to open a refused codec")

    monkeypatch.setattr(audio.sf, "SoundFile", never)
    with pytest.raises(InvalidAudio, match=f"codec {named} is not supported") as caught:
        probe_wav(riff(fmt + chunk(b"data", bytes(4180))))
    assert caught.value.extra["reason"] == "unsupported-codec" and "pcm_s16le" in caught.value.detail
    assert caught.value.extra["subtype"] == named.removeprefix("with format tag ")


def test_an_extensible_pcm_header_is_still_read() -> None:
    assert probe_wav(riff(_extensible(0x0001) + chunk(b"data", PCM))).subtype == "PCM_16"


def test_a_wav_of_thousands_of_empty_chunks_is_refused_before_it_is_walked() -> None:
    """6 M empty chunks before the samples cost 12 s of CPU to walk twice; a real file holds a dozen or two."""
    many = riff(FMT + chunk(b"JUNK", b"") * 300 + chunk(b"data", PCM))
    assert probe_wav(many).duration == pytest.approx(1.0)  # a padded file is still read
    with pytest.raises(InvalidAudio, match="holds over 1000 chunks"):
        probe_wav(riff(FMT + chunk(b"JUNK", b"") * 1001 + chunk(b"data", PCM)))


def test_headers_that_contradict_their_samples_say_so() -> None:
    alaw = chunk(b"fmt ", struct.pack("<HHIIHH", 6, 1, RATE, RATE, 1, 8))
    assert probe_wav(riff(alaw + chunk(b"data", bytes(RATE)))).duration == pytest.approx(1.0)  # A-law as written
    alaw_16 = chunk(b"fmt ", struct.pack("<HHIIHH", 6, 1, RATE, RATE * 2, 2, 16))  # read a byte a sample: twice as long
    with pytest.raises(InvalidAudio, match="A-law at 16 bits a sample, but A-law and µ-law samples are 8 bits"):
        probe_wav(riff(alaw_16 + chunk(b"data", bytes(RATE))))
    with pytest.raises(InvalidAudio, match="samples but no 'fmt ' chunk"):
        probe_wav(riff(chunk(b"data", PCM)))
    float_16 = chunk(b"fmt ", struct.pack("<HHIIHH", 3, 1, RATE, RATE * 2, 2, 16))  # libsndfile: "internal error"
    with pytest.raises(InvalidAudio, match="float samples of 16 bits, but float WAVs hold 32- or 64-bit samples"):
        probe_wav(riff(float_16 + chunk(b"data", PCM)))


def test_64_bit_integer_samples_are_refused_with_how_to_convert() -> None:
    """scipy.io.wavfile.write keeps numpy's int64: a valid WAV that no decoder here reads."""
    int64 = chunk(b"fmt ", struct.pack("<HHIIHH", 1, 1, RATE, RATE * 8, 8, 64))
    with pytest.raises(InvalidAudio, match=r"64-bit integer samples; PCM WAVs are read at 8 to 32 bits.*int16, int32"):
        probe_wav(riff(int64 + chunk(b"data", bytes(RATE * 8))))


def test_two_descriptions_or_two_runs_of_samples_are_refused() -> None:
    """libsndfile reads the last of each: a second fmt at 8 kHz doubled a 16-kHz file's length, a second data
    chunk dropped the first part of the audio."""
    slow = chunk(b"fmt ", struct.pack("<HHIIHH", 1, 1, RATE // 2, RATE, 2, 16))
    with pytest.raises(InvalidAudio, match="two 'fmt ' chunks that describe the samples differently"):
        probe_wav(riff(FMT + slow + chunk(b"data", PCM)))
    with pytest.raises(InvalidAudio, match="two 'data' chunks"):
        probe_wav(riff(FMT + chunk(b"data", PCM) + chunk(b"data", PCM[:RATE])))
