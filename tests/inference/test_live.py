"""LiveGenerator: audio and words arriving in pieces give the offline poses, each as early as its inputs allow."""

from __future__ import annotations

import io
import json

import numpy as np
import pytest
import soundfile as sf

from app.errors import InvalidAudio, OverLimit
from app.inference import GestureModel
from app.inference.live import LiveGenerator
from app.settings import DEFAULT_MODEL_STORE
from app.speech.audio import decode_wav
from app.speech.transcripts import Word, parse_transcript
from benchmarks.timing import speechlike

WORDS = [Word(w, 0.3 + 0.45 * i, 0.3 + 0.45 * i + 0.35) for i, w in
         enumerate("so I think that we should all go there now because it is late".split())]


@pytest.fixture(scope="module")
def demo() -> GestureModel:
    return GestureModel.load(DEFAULT_MODEL_STORE / "demo")


def offline(model: GestureModel, samples: np.ndarray, rate: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """The /v1/gestures rollout of a 16-bit WAV of ``samples``, and the WAV's interleaved int16 samples."""
    buffer = io.BytesIO()
    sf.write(buffer, samples, rate, subtype="PCM_16", format="WAV")
    audio = decode_wav(buffer.getvalue())
    pcm, _ = sf.read(io.BytesIO(buffer.getvalue()), dtype="int16", always_2d=True)
    words = json.dumps([{"word": w.word, "start": w.start, "end": w.end} for w in WORDS])
    speech = model.speech_features(audio, parse_transcript(words, duration=audio.duration))
    return model.generate_all(speech, seed), pcm.astype("<i2")


@pytest.mark.parametrize(("rate", "channels", "chunk"), [(44100, 2, 0.1), (16000, 1, 0.037), (22050, 1, 1.3)])
def test_live_poses_equal_the_offline_rollout(demo: GestureModel, rate: int, channels: int, chunk: float) -> None:
    seconds = 7.3
    expected, pcm = offline(demo, speechlike(seconds, rate, channels), rate, seed=5)
    live = LiveGenerator(demo, 5, sample_rate=rate, channels=channels, encoding="pcm_s16le",
                         max_seconds=300, max_words=5000)
    live.add_words(WORDS)  # every word before its frames are due
    raw, step = pcm.tobytes(), int(rate * chunk) * channels * 2 + 1  # odd sizes split samples across chunks
    poses, sent = [], 0
    while sent < len(raw):
        block = live.add_audio(raw[sent : sent + step])
        sent += step
        poses.append(block)
        # A pose leaves once the audio up to its frame + 20 frames (1 s) has arrived, not later.
        heard = live.seconds
        assert live.made >= min(len(expected), int((heard - 1.0) * 20) - 2) or heard < 1.2
    poses.append(live.finish())
    got = np.concatenate(poses)
    assert got.shape == expected.shape
    np.testing.assert_allclose(got, expected, atol=1e-5, rtol=0)


def test_words_after_their_frames_leave_those_frames_alone(demo: GestureModel) -> None:
    samples = speechlike(4.0, 16000)
    pcm = (samples[:, 0] * 32767).astype("<i2").tobytes()
    live = LiveGenerator(demo, 1, sample_rate=16000, channels=1, encoding="pcm_s16le", max_seconds=300, max_words=50)
    early = live.add_audio(pcm[: 16000 * 2 * 3])  # 3 s: poses up to about 2 s
    live.add_words(WORDS[:3])  # words of 0.3-1.6 s, too late for those poses
    rest = np.concatenate([live.add_audio(pcm[16000 * 2 * 3 :]), live.finish()])
    silent = LiveGenerator(demo, 1, sample_rate=16000, channels=1, encoding="pcm_s16le", max_seconds=300,
                           max_words=50)
    reference = np.concatenate([silent.add_audio(pcm), silent.finish()])
    assert len(early) + len(rest) == len(reference) == 80
    np.testing.assert_array_equal(early, reference[: len(early)])


def test_bad_live_input_is_refused_clearly(demo: GestureModel) -> None:
    with pytest.raises(InvalidAudio, match="encoding"):
        LiveGenerator(demo, 1, sample_rate=16000, channels=1, encoding="mp3", max_seconds=10, max_words=5)
    with pytest.raises(InvalidAudio, match="sample_rate"):
        LiveGenerator(demo, 1, sample_rate=4000, channels=1, encoding="pcm_s16le", max_seconds=10, max_words=5)
    live = LiveGenerator(demo, 1, sample_rate=16000, channels=1, encoding="float32le", max_seconds=1, max_words=2)
    with pytest.raises(InvalidAudio, match="finite"):
        live.add_audio(np.array([0.0, np.nan], "<f4").tobytes())
    with pytest.raises(OverLimit):
        live.add_audio(np.zeros(17000, "<f4").tobytes())
    with pytest.raises(OverLimit):
        live.add_words(WORDS[:3])
