"""Acoustic frames: exact frame clock, MFCC/mel equal to librosa's reference, pitch and energy that mean what they say."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
import scipy.fft
import scipy.signal

from app.speech.acoustic import (
    AUDIO_FEATURES,
    N_FFT,
    _dct_basis,
    _fast_length,
    _mel_basis,
    all_audio_frames,
    audio_frames,
    mel_frames,
    mfcc_frames,
    prosody_frames,
)
from app.speech.audio import HOP, SAMPLE_RATE, Audio, decode_wav
from tests.speech.conftest import MakeWav, audio_of, tone, wav_bytes

FEATURES = {"mfcc": mfcc_frames, "mel": mel_frames, "prosody": prosody_frames}


def _librosa_log_mel(samples: np.ndarray, n_mels: int) -> np.ndarray:
    """(frames, n_mels) the textbook librosa pipeline with the same window, hop and centring."""
    import librosa  # here, not at module level: librosa.filters imports scipy.signal (seconds)

    power = librosa.feature.melspectrogram(
        y=samples, sr=SAMPLE_RATE, n_fft=N_FFT, hop_length=HOP, window="hann", center=True, pad_mode="constant",
        power=2.0, n_mels=n_mels, fmin=0.0, fmax=SAMPLE_RATE / 2,
    )
    return librosa.power_to_db(power, ref=1.0, amin=1e-10, top_db=None).T


def _broadband(seconds: float, rate: int, top: float = 7500.0) -> np.ndarray:
    """The same continuous signal at any sample rate: 80 sines at fixed random frequencies below ``top`` Hz."""
    rng = np.random.default_rng(3)
    freqs, phases = rng.uniform(50.0, top, 80), rng.uniform(0, 2 * np.pi, 80)
    t = np.arange(round(seconds * rate)) / rate
    return 0.04 * np.sin(2 * np.pi * freqs[:, None] * t[None, :] + phases[:, None]).sum(axis=0)


def _noisy_tone(freq: float, seconds: float, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return (tone(freq, seconds, SAMPLE_RATE) + 0.05 * rng.standard_normal(round(seconds * SAMPLE_RATE))).astype(
        np.float32
    )


@pytest.mark.parametrize(("seconds", "frames"), [(1.0, 20), (1.01, 21), (29.999, 600), (30.0, 600), (1 / 16000, 1)])
@pytest.mark.parametrize("kind", sorted(AUDIO_FEATURES))
def test_audio_frames_has_exactly_ceil_duration_times_fps_rows(kind: str, seconds: float, frames: int) -> None:
    audio = audio_of(np.zeros(round(seconds * SAMPLE_RATE)))
    out = audio_frames(audio, kind)
    assert out.shape == (frames, AUDIO_FEATURES[kind]) and out.dtype == np.float32 and np.isfinite(out).all()


def test_audio_frames_count_follows_the_original_duration_after_resampling(make_wav: MakeWav) -> None:
    # 1.01 s at 44.1 kHz: 44541 samples there, 16160 here; both clocks give 21 frames.
    audio = decode_wav(make_wav(seconds=1.01, rate=44100, channels=2))
    assert audio_frames(audio, "mfcc+prosody").shape == (21, 28)


@pytest.mark.slow  # imports librosa.filters (about 2 s once); still run by default
def test_mfcc_and_mel_frames_equal_the_librosa_reference() -> None:
    import librosa

    for n_mels in (26, 64, 128):
        np.testing.assert_allclose(_mel_basis(n_mels).T, librosa.filters.mel(sr=SAMPLE_RATE, n_fft=N_FFT, n_mels=n_mels),
                                   atol=1e-7)
    samples = _noisy_tone(300.0, 2.0)
    audio = audio_of(samples)
    reference = scipy.fft.dct(_librosa_log_mel(samples, 26), type=2, norm="ortho", axis=1)[:40]
    np.testing.assert_allclose(mfcc_frames(audio), reference, atol=1e-3)
    np.testing.assert_allclose(mel_frames(audio), _librosa_log_mel(samples, 64)[:40], atol=1e-3)


def test_dct_and_fft_lengths_equal_scipy() -> None:
    log_mel = np.random.default_rng(5).normal(0.0, 30.0, (50, 40))
    for keep in (13, 26, 40):
        np.testing.assert_allclose(log_mel @ _dct_basis(40, keep),
                                   scipy.fft.dct(log_mel, type=2, norm="ortho", axis=1)[:, :keep], atol=1e-10)
    for n in (1, 7, 97, 1067, 1103, 7919):
        assert _fast_length(n) == scipy.fft.next_fast_len(n, real=True)


def test_mfcc_frames_of_a_steady_tone_are_steady_and_repeatable() -> None:
    audio = audio_of(tone(440.0, 2.0, SAMPLE_RATE))
    first, second = mfcc_frames(audio), mfcc_frames(audio)
    np.testing.assert_array_equal(first, second)
    interior = first[1:-1]  # the edge frames see zero padding
    assert np.abs(interior - interior.mean(axis=0)).max() < 0.05
    assert mfcc_frames(audio, n_mfcc=13).shape == (40, 13)
    np.testing.assert_allclose(mfcc_frames(audio, n_mfcc=13), first[:, :13])


@pytest.mark.parametrize("rate", [22050, 44100, 48000])
def test_mfcc_frames_agree_across_source_sample_rates(rate: int) -> None:
    """Train/serve parity: one signal recorded at 16 kHz and at another rate gives the same features."""
    native = mfcc_frames(decode_wav(wav_bytes(_broadband(0.5, SAMPLE_RATE), SAMPLE_RATE, subtype="FLOAT")))
    other = mfcc_frames(decode_wav(wav_bytes(_broadband(0.5, rate), rate, subtype="FLOAT")))
    assert np.abs(other[2:-2] - native[2:-2]).max() < 0.5


def test_mel_frames_of_8_khz_audio_agree_below_its_nyquist() -> None:
    # Telephone-rate audio has nothing above 4 kHz: the bands below match 16 kHz audio, the rest are empty.
    native = mel_frames(decode_wav(wav_bytes(_broadband(0.5, SAMPLE_RATE, 3400.0), SAMPLE_RATE, subtype="FLOAT")))
    narrow = mel_frames(decode_wav(wav_bytes(_broadband(0.5, 8000, 3400.0), 8000, subtype="FLOAT")))
    band_hz = np.fft.rfftfreq(N_FFT, 1 / SAMPLE_RATE)[_mel_basis(64).argmax(axis=0)]
    below, above = band_hz < 3300.0, band_hz > 4500.0
    assert np.abs(narrow[2:-2, below] - native[2:-2, below]).max() < 0.5
    assert narrow[2:-2, above].max() < native[2:-2, below].min() - 30.0


def test_mel_frames_put_a_tone_in_its_band_and_silence_on_the_floor() -> None:
    mel = mel_frames(audio_of(np.concatenate([tone(1000.0, 1.0, SAMPLE_RATE), np.zeros(SAMPLE_RATE)])))
    band_peaks = np.fft.rfftfreq(N_FFT, 1 / SAMPLE_RATE)[_mel_basis(64).argmax(axis=0)]
    assert abs(band_peaks[int(np.argmax(mel[10]))] - 1000.0) < 60.0
    assert mel[10].max() - np.median(mel[10]) > 40.0
    np.testing.assert_allclose(mel[-5:], -100.0, atol=1e-4)  # digital silence sits on the 1e-10 floor


def test_prosody_frames_centre_frame_i_at_i_over_fps() -> None:
    click = np.zeros(2 * SAMPLE_RATE)
    click[int(0.5 * SAMPLE_RATE)] = 1.0  # at 0.5 s → frame 10
    energy = prosody_frames(audio_of(click))[:, 1]
    assert int(np.argmax(energy)) == 10
    assert energy[9] == pytest.approx(energy[11], abs=1e-6)  # symmetric window around the centre


@pytest.mark.parametrize("freq", [80.0, 120.0, 200.0, 310.0, 450.0])
def test_prosody_frames_pitch_of_a_pure_tone(freq: float) -> None:
    pitch = np.exp(prosody_frames(audio_of(tone(freq, 1.0, SAMPLE_RATE)))[2:-2, 0])
    np.testing.assert_allclose(pitch, freq, rtol=5e-3)


def test_prosody_frames_pitch_of_a_harmonic_voice_has_no_octave_errors() -> None:
    # A 120 Hz sawtooth has strong harmonics at 240, 360 ... Hz; the period must still be 1/120 s.
    t = np.arange(SAMPLE_RATE) / SAMPLE_RATE
    saw = 0.3 * scipy.signal.sawtooth(2 * np.pi * 120.0 * t)
    pitch = np.exp(prosody_frames(audio_of(saw))[2:-2, 0])
    np.testing.assert_allclose(pitch, 120.0, rtol=1e-2)


def test_prosody_frames_silence_and_noise_are_unvoiced() -> None:
    rng = np.random.default_rng(1)
    silence = prosody_frames(audio_of(np.zeros(SAMPLE_RATE)))
    np.testing.assert_array_equal(silence[:, 0], 0.0)
    np.testing.assert_allclose(silence[:, 1], np.log(1e-10), rtol=1e-6)
    noise = prosody_frames(audio_of(0.3 * rng.standard_normal(SAMPLE_RATE)))
    assert np.mean(noise[:, 0] == 0.0) > 0.9


def test_prosody_frames_energy_tracks_level() -> None:
    quiet, loud = (prosody_frames(audio_of(tone(200.0, 1.0, SAMPLE_RATE, amp)))[5, 1] for amp in (0.1, 0.2))
    assert loud - quiet == pytest.approx(np.log(4.0), abs=1e-3)  # twice the amplitude, four times the power
    assert quiet == pytest.approx(np.log(0.1**2 / 2), abs=1e-2)  # mean square of a sine


def test_prosody_frames_pitch_follows_voicing_within_an_utterance() -> None:
    voiced = tone(150.0, 1.0, SAMPLE_RATE)
    pitch = prosody_frames(audio_of(np.concatenate([voiced, np.zeros(SAMPLE_RATE), voiced])))[:, 0]
    assert np.all(pitch[3:17] > 0) and np.all(pitch[23:37] == 0) and np.all(pitch[43:57] > 0)


def test_audio_frames_concatenates_in_name_order() -> None:
    audio = audio_of(_noisy_tone(220.0, 1.0))
    both = audio_frames(audio, "mel+prosody")
    np.testing.assert_array_equal(both[:, :64], mel_frames(audio))
    np.testing.assert_array_equal(both[:, 64:], prosody_frames(audio))
    np.testing.assert_array_equal(audio_frames(audio, "mfcc"), mfcc_frames(audio))


def test_all_audio_frames_matches_the_single_features() -> None:
    audio = audio_of(_noisy_tone(220.0, 1.0))
    every = all_audio_frames(audio)
    assert set(every) == set(FEATURES)
    for name, function in FEATURES.items():
        np.testing.assert_array_equal(every[name], function(audio))


def test_audio_frames_rejects_unknown_kind_and_wrong_rate() -> None:
    with pytest.raises(ValueError, match="unknown audio feature kind 'mfcc\\+mel'"):
        audio_frames(audio_of(np.zeros(800)), "mfcc+mel")
    with pytest.raises(ValueError, match="16000 Hz"):
        mfcc_frames(Audio(samples=np.zeros(4410, dtype=np.float32), sample_rate=44100, duration=0.1))


def test_app_speech_audio_modules_import_neither_fastapi_nor_torch() -> None:
    code = (
        "import sys, app.speech.audio, app.speech.acoustic; "
        "bad = sorted(m for m in ('fastapi', 'torch', 'transformers') if m in sys.modules); "
        "assert not bad, bad"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr


@pytest.mark.parametrize("kind", ["mfcc", "mel", "prosody", "mfcc+prosody"])
def test_audio_frames_at_any_offset_equal_the_whole_utterance(kind: str) -> None:
    """What a live stream computes: rows from the samples received so far (up to (i + 1) × HOP for row i),
    in pieces of any size, equal the offline rows."""
    from app.speech.acoustic import audio_frames, audio_frames_at
    from app.speech.audio import HOP, Audio, frame_count

    rng = np.random.default_rng(4)
    seconds = 3.37
    samples = (0.3 * np.sin(np.arange(int(16000 * seconds)) * 0.05) + 0.05 * rng.standard_normal(int(16000 * seconds)))
    audio = Audio(samples=samples.astype(np.float32), sample_rate=16000, duration=seconds)
    whole = audio_frames(audio, kind)
    n = frame_count(seconds)
    rows, first = [], 0
    for count in (1, 7, 2, 30, 13):
        received = audio.samples[: (first + count) * HOP]  # no sample beyond what these rows need
        rows.append(audio_frames_at(received, kind, first, count))
        first += count
    rows.append(audio_frames_at(audio.samples, kind, first, n - first))  # the end: zeros past the last sample
    np.testing.assert_allclose(np.concatenate(rows), whole, rtol=1e-5, atol=1e-5)  # FFT batch sizes round apart


def test_acoustic_frames_are_computed_as_sliced_and_equal_the_whole_utterance() -> None:
    from app.speech.acoustic import AcousticFrames, audio_frames
    from app.speech.audio import Audio

    samples = (0.3 * np.sin(np.arange(16000 * 4) * 0.05)).astype(np.float32)
    audio = Audio(samples=samples, sample_rate=16000, duration=4.0)
    blocks: list[int] = []

    def normalise(rows: np.ndarray) -> np.ndarray:
        blocks.append(len(rows))
        return (rows - 1.0) / 2.0

    frames = AcousticFrames(audio, "mfcc", transform=normalise)
    assert frames.shape == (80, 26) and len(frames) == 80
    first = frames[0:29].copy()
    assert blocks == [29]  # the first block's rows only
    middle = frames[20:60]
    assert blocks == [29, 31]  # each row once, in order
    whole = (audio_frames(audio, "mfcc") - 1.0) / 2.0
    np.testing.assert_allclose(first, whole[:29], rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(middle, whole[20:60], rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(np.asarray(frames), whole, rtol=1e-5, atol=1e-5)
    assert blocks == [29, 31, 20]
    with pytest.raises(TypeError, match="contiguous slices"):
        frames[::2]
