"""LiveGenerator: audio and words arriving in pieces give the offline poses, each as early as its inputs allow."""

from __future__ import annotations

import io
import json

import numpy as np
import pytest
import soundfile as sf

from app.errors import InvalidAudio, InvalidTranscript, OverLimit
from app.inference import GestureModel
from app.inference.live import LiveGenerator
from app.settings import DEFAULT_MODEL_STORE
from app.speech.audio import decode_wav
from app.speech.timed_words import RawWord
from app.speech.transcripts import parse_transcript
from benchmarks.timing import speechlike

WORDS = [RawWord(w, 0.3 + 0.45 * i, 0.3 + 0.45 * i + 0.35, f"word {i}") for i, w in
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


def test_live_polarity_inverted_stereo_gives_the_offline_poses(demo: GestureModel) -> None:
    """Each chunk of inverted stereo is rescued as the whole file is (app.speech.audio.downmix)."""
    mono = speechlike(7.3, 16000, 1)  # the words' 7 s
    expected, pcm = offline(demo, np.concatenate([mono, -mono], axis=1), 16000, seed=2)
    assert np.abs(expected).max() > 0.05
    live = LiveGenerator(demo, 2, sample_rate=16000, channels=2, encoding="pcm_s16le", max_seconds=60, max_words=50)
    live.add_words(WORDS)
    step = 1600 * 2  # 100-ms chunks of interleaved frames
    flat = pcm.reshape(-1)
    poses = [live.add_audio(flat[at:at + step].tobytes()) for at in range(0, len(flat), step)]
    got = np.concatenate([*poses, live.finish()])
    silence, _ = offline(demo, np.zeros_like(mono), 16000, seed=2)
    assert np.abs(expected - silence).max() > 0.01  # the speech moved the poses, so the rescue is what is tested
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
    # Equal but for float rounding: the two runs encode different blocks, and on some CPUs ONNX Runtime's
    # kernels round differently by block size (3e-7 on AVX2); words that had reached them would move far more.
    np.testing.assert_allclose(early, reference[: len(early)], atol=1e-5, rtol=0)


def test_bad_live_input_is_refused_clearly(demo: GestureModel) -> None:
    with pytest.raises(InvalidAudio, match="encoding"):
        LiveGenerator(demo, 1, sample_rate=16000, channels=1, encoding="mp3", max_seconds=10, max_words=5)
    with pytest.raises(InvalidAudio, match="sample_rate"):
        LiveGenerator(demo, 1, sample_rate=4000, channels=1, encoding="pcm_s16le", max_seconds=10, max_words=5)
    with pytest.raises(InvalidAudio, match="sample_rate is 16000.5"):
        LiveGenerator(demo, 1, sample_rate=16000.5, channels=1, encoding="pcm_s16le", max_seconds=10, max_words=5)
    # 16000.0 and 1.0, as Python's audio libraries give them: whole numbers, taken as such
    assert LiveGenerator(demo, 1, sample_rate=16000.0, channels=1.0, encoding="pcm_s16le", max_seconds=10,
                         max_words=5).sample_rate == 16000
    live = LiveGenerator(demo, 1, sample_rate=16000, channels=1, encoding="float32le", max_seconds=1, max_words=2)
    with pytest.raises(InvalidAudio, match="finite"):
        live.add_audio(np.array([0.0, np.nan], "<f4").tobytes())
    with pytest.raises(OverLimit):
        live.add_audio(np.zeros(17000, "<f4").tobytes())
    with pytest.raises(OverLimit):
        live.add_words(WORDS[:3])


def live_poses(model: GestureModel, pcm: bytes, messages: list[list[RawWord]]) -> np.ndarray:
    live = LiveGenerator(model, 3, sample_rate=16000, channels=1, encoding="pcm_s16le", max_seconds=60, max_words=500)
    for words in messages:
        live.add_words(words)
    step = 1600 * 2  # 100 ms
    return np.concatenate([live.add_audio(pcm[i : i + step]) for i in range(0, len(pcm), step)] + [live.finish()])


def test_words_sent_one_by_one_give_the_poses_of_words_sent_at_once(demo: GestureModel) -> None:
    """Each words message makes a new plan of word windows, which takes the windows it shares with the plan
    before; that must change nothing (a long transcript, so there are several windows to share)."""
    words = [RawWord(("we", "talked", "about", "the", "plan", "for", "next", "year")[i % 8], 0.2 + 0.3 * i,
                     0.2 + 0.3 * i + 0.25, f"word {i}") for i in range(150)]
    pcm = (speechlike(46.0, 16000)[:, 0] * 32767).astype("<i2").tobytes()
    at_once = live_poses(demo, pcm, [words])
    np.testing.assert_array_equal(live_poses(demo, pcm, [[w] for w in words]), at_once)
    # Silence labels are no words, and a word sent again (a retry) counts once.
    noisy = [[w, RawWord("<sil>", w.end, w.end + 0.04, "sil"), w] for w in words]
    np.testing.assert_array_equal(live_poses(demo, pcm, noisy), at_once)


def test_live_words_are_checked_as_uploads_are(demo: GestureModel) -> None:
    live = LiveGenerator(demo, 1, sample_rate=16000, channels=1, encoding="pcm_s16le", max_seconds=60, max_words=500)
    live.add_words(WORDS[:4])
    with pytest.raises(InvalidTranscript, match=r'"late" \(words message 2, word 0, 0.700-1.000 s\) overlaps "I"'):
        live.add_words([RawWord("late", 0.7, 1.0, "words message 2, word 0"), RawWord("now", 5.0, 5.2, "x")])
    assert [w.word for w in live.words] == ["so", "I", "think", "that"]  # a refused message keeps nothing
    live.add_words([RawWord("then", 0.645, 0.755, "y")])  # 5 ms into "so" and "I": aligner rounding, not an overlap
    with pytest.raises(InvalidTranscript, match="ends before it starts"):
        live.add_words([RawWord("back", 3.0, 2.0, "z")])
    with pytest.raises(InvalidTranscript, match="more than 12 a second"):
        live.add_words([RawWord(f"w{i}", 10 + i * 0.001, 10 + i * 0.001, "d") for i in range(200)])
    assert [w.word for w in live.words] == ["so", "then", "I", "think", "that"]
    symbols = LiveGenerator(demo, 1, sample_rate=16000, channels=1, encoding="pcm_s16le", max_seconds=60, max_words=500)
    symbols.add_words([RawWord("<" * 99, i * 0.04, i * 0.04 + 0.03, f"s{i}") for i in range(30)])  # a token a symbol
    with pytest.raises(InvalidTranscript, match=r"30 words \(fillers aside\) make 2970 sub-word tokens"):
        symbols.add_audio(np.zeros(16000 * 3, "<i2").tobytes())


def test_live_words_skip_invisible_labels_and_controls(demo: GestureModel) -> None:
    live = LiveGenerator(demo, 1, sample_rate=16000, channels=1, encoding="pcm_s16le", max_seconds=60, max_words=500)
    live.add_words([RawWord("\u200b", 0.1, 0.2, "a"), RawWord("h\x00i", 0.3, 0.5, "b"), RawWord("sil", 0.5, 0.6, "c")])
    assert [w.word for w in live.words] == ["hi"]
    live.add_words([RawWord("hi", 0.3, 0.5, "a retry, cleaned the same way")])
    assert [w.word for w in live.words] == ["hi"]


@pytest.mark.parametrize(("field", "value", "detail"), [
    ("sample_rate", "16000", 'sample_rate is "16000"; send it as a whole JSON number, like {"sample_rate": 16000}.'),
    ("sample_rate", 16000.5, "sample_rate is 16000.5; send it as a whole JSON number"),
    ("channels", True, 'channels is true; send it as a whole JSON number, like {"channels": 1}.'),
    ("channels", "1", 'channels is "1"; send it as a whole JSON number'),
    ("sample_rate", 4000, "sample_rate 4000 is not supported; send 8000 to 96000 Hz."),
    ("channels", 9, "channels 9 is not supported; send 1 to 8 interleaved channels."),
])
def test_live_start_values_of_the_wrong_kind_say_so(demo: GestureModel, field: str, value: object, detail: str) -> None:
    start = {"sample_rate": 16000, "channels": 1} | {field: value}
    with pytest.raises(InvalidAudio) as refused:
        LiveGenerator(demo, 1, **start, encoding="pcm_s16le", max_seconds=60, max_words=50)  # type: ignore[arg-type]
    assert str(refused.value.detail).startswith(detail)
    assert LiveGenerator(demo, 1, sample_rate=16000.0, channels=1, encoding="pcm_s16le", max_seconds=60,  # type: ignore[arg-type]
                         max_words=50).sample_rate == 16000  # what JS and Python audio APIs give


def test_windows_reused_between_words_messages_change_no_pose(demo: GestureModel, monkeypatch: pytest.MonkeyPatch) -> None:
    """Words arriving one a message while the audio streams (10 s ahead, so earlier windows are asked for again
    after the plan changed): the poses are bit for bit those of the same session encoding every plan afresh."""
    from app.speech.text import TextEncoder

    long_words = ("unbelievably", "extraordinary", "conversations", "misunderstanding", "photosynthesis",
                  "neighbourhood", "wonderfully", "quarterbacks")  # two sub-words each: 300 tokens, three windows
    words = [RawWord(long_words[i % 8], 0.2 + 0.3 * i, 0.2 + 0.3 * i + 0.25, f"word {i}") for i in range(150)]
    pcm = (speechlike(46.0, 16000)[:, 0] * 32767).astype("<i2").tobytes()

    def session() -> tuple[np.ndarray, int]:
        live = LiveGenerator(demo, 3, sample_rate=16000, channels=1, encoding="pcm_s16le", max_seconds=60, max_words=500)
        poses, sent, step = [], 0, 3200  # 100-ms chunks
        for at in range(0, len(pcm), step):
            while sent < len(words) and words[sent].start < at / 32000 + 10.0:
                live.add_words([words[sent]])
                sent += 1
            poses.append(live.add_audio(pcm[at : at + step]))
        return np.concatenate([*poses, live.finish()]), len(calls)

    calls: list[object] = []
    forward = demo.text_encoder.forward
    monkeypatch.setattr(demo.text_encoder, "forward", lambda feeds: calls.append(1) or forward(feeds))
    reused, reused_calls = session()
    plain = TextEncoder.lazy_word_vectors
    monkeypatch.setattr(TextEncoder, "lazy_word_vectors", lambda self, w, reuse=None, **kw: plain(self, w, **kw))
    calls.clear()
    fresh, fresh_calls = session()
    np.testing.assert_array_equal(reused, fresh)
    assert reused_calls < fresh_calls, (reused_calls, fresh_calls)  # and the reuse saved encoder runs
