"""Word vectors and their alignment to frames: a tiny tokenizer with a fake forward, a fake encoder, the real one."""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any

import json
from pathlib import Path

import numpy as np
import pytest
from tokenizers import Tokenizer, models, normalizers, pre_tokenizers, processors

from app.errors import InvalidBundle, InvalidTranscript
from app.speech.text import TextEncoder, frame_words, is_filler, plan_windows, text_frames
from app.speech.transcripts import Transcript, Word

REAL_ENCODER = Path(__file__).resolve().parents[2] / "model_store" / "text-encoders" / "all-minilm-l6-v2"
VOCAB = ["[PAD]", "[UNK]", "[CLS]", "[SEP]", "i", "think", "play", "##ing", "the", "bank", "river", "money", ",", "."]


def tiny_tokenizer() -> Tokenizer:
    """A BERT-style WordPiece tokenizer over VOCAB: "playing" -> play ##ing, "Um," -> [UNK] ,."""
    tokenizer = Tokenizer(models.WordPiece({t: i for i, t in enumerate(VOCAB)}, unk_token="[UNK]"))
    tokenizer.normalizer = normalizers.BertNormalizer(lowercase=True)
    tokenizer.pre_tokenizer = pre_tokenizers.BertPreTokenizer()
    tokenizer.post_processor = processors.TemplateProcessing(single="[CLS] $A [SEP]", special_tokens=[("[CLS]", 2), ("[SEP]", 3)])
    return tokenizer


def probe_forward(feeds: dict[str, np.ndarray]) -> np.ndarray:
    """Fake encoder: each token's vector is (token id, position in its window, window length, 1)."""
    ids, mask = feeds["input_ids"], feeds["attention_mask"]
    positions = np.broadcast_to(np.arange(ids.shape[1]), ids.shape)
    lengths = np.broadcast_to(mask.sum(1, keepdims=True), ids.shape)
    return np.stack([ids, positions, lengths, np.ones_like(ids)], axis=-1).astype(np.float32)


def probe_encoder(max_length: int = 64) -> TextEncoder:
    return TextEncoder(tiny_tokenizer(), probe_forward, id="probe", dim=4, max_length=max_length,
                       silence_vector=np.zeros(4), filler_vector=np.full(4, -1.0))


class FakeEncoder:
    """The interface text_frames needs: each word's vector is (its index + 1) in every dimension."""

    dim = 3
    silence_vector = np.zeros(3, dtype=np.float32)
    filler_vector = np.full(3, -1.0, dtype=np.float32)

    def word_vectors(self, words: list[str]) -> np.ndarray:
        return np.repeat(np.arange(1, len(words) + 1, dtype=np.float32)[:, None], 3, axis=1)

    def lazy_word_vectors(self, words: list[str], max_tokens: int | None = None) -> Any:
        vectors = self.word_vectors(words)
        return SimpleNamespace(get=lambda indices: vectors[indices])


# --- windows ---------------------------------------------------------------------------------------------


def test_plan_windows_fit_budget_cover_words_and_keep_context() -> None:
    counts = [1, 2, 1, 3, 1, 1, 2, 1, 1, 1, 2, 1, 1, 1, 1, 2, 1, 1]
    windows, owner = plan_windows(counts, budget=8)
    assert windows[0][0] == 0 and windows[-1][1] == len(counts)
    assert all(sum(counts[a:b]) <= 8 for a, b in windows)
    for i, k in enumerate(owner):
        first, last = windows[k]
        assert first <= i < last
        if 0 < first and last < len(counts):  # an inner window: the word is not at its cut
            assert first < i < last - 1


def test_plan_windows_one_window_when_it_fits_and_giant_word_alone() -> None:
    assert plan_windows([1, 1, 1], budget=8) == ([(0, 3)], [0, 0, 0])
    windows, owner = plan_windows([1, 20, 1], budget=4)
    assert (1, 2) in windows and all(a < b for a, b in windows)
    assert windows[owner[1]] == (1, 2)


def test_plan_windows_empty() -> None:
    assert plan_windows([], budget=8) == ([], [])


# --- contextual vectors with the probe forward -----------------------------------------------------------


def test_contextual_vectors_average_sub_words_of_each_word() -> None:
    vectors = probe_encoder().contextual_vectors(["I", "think", "playing", "Money."])
    # Token ids: [CLS]=2, i=4, think=5, play=6 ##ing=7, money=11 .=13, [SEP]=3.
    assert vectors[:, 0].tolist() == [4.0, 5.0, 6.5, 12.0]
    assert vectors[:, 1].tolist() == [1.0, 2.0, 3.5, 5.5]  # positions after [CLS]
    assert vectors[:, 2].tolist() == [8.0] * 4  # one window of 8 tokens


def test_contextual_vectors_long_input_windows_keep_mapping_and_context() -> None:
    words = ["the", "river", "bank", "playing", "money", "i", "think"] * 6  # 48 tokens
    encoder = probe_encoder(max_length=12)  # 10 tokens of words a window
    vectors = encoder.contextual_vectors(words)
    single = probe_encoder().contextual_vectors([w for w in words[:7]])
    assert np.array_equal(vectors[:7, 0], single[:, 0])  # every word mapped to its own sub-words
    assert np.array_equal(vectors[:, 0], np.tile(single[:, 0], 6))
    assert vectors[:, 2].max() <= 12
    positions, lengths = vectors[:, 1], vectors[:, 2]
    inner = slice(7, 41)
    assert (positions[inner] >= 2).all() and (lengths[inner] - positions[inner] >= 2).all()


def test_contextual_vectors_word_without_tokens_gets_silence() -> None:
    vectors = probe_encoder().contextual_vectors(["i", "", "think"])
    assert vectors[1].tolist() == [0.0] * 4 and vectors[2, 0] == 5.0


def test_word_vectors_fillers_share_vector_and_leave_context() -> None:
    encoder = probe_encoder()
    vectors = encoder.word_vectors(["I", "Um,", "think", "uh", "LIKE"])
    assert np.array_equal(vectors[[1, 3, 4]], np.full((3, 4), -1.0))
    assert np.array_equal(vectors[[0, 2]], encoder.contextual_vectors(["I", "think"]))
    assert encoder.word_vectors([]).shape == (0, 4)


def test_is_filler_ignores_case_and_punctuation() -> None:
    assert is_filler("Uh,") and is_filler(" hmm...") and not is_filler("umbrella") and not is_filler("")


# --- alignment -------------------------------------------------------------------------------------------


def test_frame_words_uses_frame_centres_and_half_open_spans() -> None:
    words = [Word("a", 0.4, 0.8), Word("b", 0.8, 0.9), Word("c", 0.35, 0.36)]
    owner = frame_words(words, 20)
    assert owner[8:16].tolist() == [0] * 8  # centres 0.40 .. 0.75 s
    assert owner[16:18].tolist() == [1, 1]  # 0.80 belongs to the word that starts there
    assert owner[7] == 2  # a 10 ms word, nearest frame 7 (0.35 s) is free
    assert (owner[:7] == -1).all() and (owner[18:] == -1).all()


def test_frame_words_short_word_does_not_steal_a_taken_frame() -> None:
    owner = frame_words([Word("a", 0.0, 1.0), Word("b", 0.51, 0.52)], 20)
    assert owner.tolist() == [0] * 20


def test_frame_words_clips_to_frame_count() -> None:
    owner = frame_words([Word("a", 0.0, 5.0), Word("b", 9.0, 9.01)], 4)
    assert owner.tolist() == [0, 0, 0, 0]


def test_text_frames_fills_words_and_silence() -> None:
    transcript = Transcript(words=(Word("hi", 0.1, 0.2), Word("there", 0.3, 0.5)), format="service-json")
    frames = text_frames(transcript, 12, FakeEncoder())
    assert frames.shape == (12, 3) and frames.dtype == np.float32
    assert frames[:, 0].tolist() == [0, 0, 1, 1, 0, 0, 2, 2, 2, 2, 0, 0]  # 20 FPS: hi at 0.10, 0.15 s
    assert np.array_equal(text_frames(list(transcript.words), 12, FakeEncoder()), frames)


def test_text_frames_empty_transcript_is_all_silence() -> None:
    frames = text_frames([], 5, FakeEncoder())
    assert frames.shape == (5, 3) and not frames.any()


# --- the real exported encoder ---------------------------------------------------------------------------


@pytest.fixture(scope="module")
def real_encoder() -> TextEncoder:
    if not (REAL_ENCODER / "model.onnx").is_file():
        pytest.skip(f"no exported text encoder at {REAL_ENCODER}; run `python -m exporter text-encoder`")
    return TextEncoder.load(REAL_ENCODER, threads=1)


def cosine(a: np.ndarray, b: np.ndarray) -> float:
    return float(a @ b / np.linalg.norm(a) / np.linalg.norm(b))


def test_real_encoder_metadata_matches_contract(real_encoder: TextEncoder) -> None:
    meta = json.loads((REAL_ENCODER / "encoder.json").read_text())
    assert real_encoder.id == meta["id"] == "all-minilm-l6-v2" and real_encoder.dim == 384
    assert meta["cosine"]["mean"] >= 0.99 or not meta["quantised"]
    assert not real_encoder.silence_vector.any() and np.linalg.norm(real_encoder.filler_vector) > 1


def test_real_encoder_is_contextual(real_encoder: TextEncoder) -> None:
    money = real_encoder.word_vectors("I went to the bank to pay in some money".split())
    river = real_encoder.word_vectors("we sat on the river bank and watched the boats".split())
    again = real_encoder.word_vectors("I went to the bank to pay in some money".split())
    assert money.shape == (10, 384) and money.dtype == np.float32
    assert cosine(money[4], river[5]) < 0.9  # "bank" differs with its sentence
    assert np.allclose(money, again)  # and is the same in the same sentence


def test_real_encoder_fillers_identical(real_encoder: TextEncoder) -> None:
    vectors = real_encoder.word_vectors(["so", "um", "I", "Uh,", "think", "hmm"])
    assert np.array_equal(vectors[1], vectors[3]) and np.array_equal(vectors[1], vectors[5])
    assert np.array_equal(vectors[1], real_encoder.filler_vector)


def test_real_encoder_long_transcript_is_windowed(real_encoder: TextEncoder) -> None:
    words = ("the quick brown fox jumps over the lazy dog while the children play outside " * 30).split()  # ~420 tokens
    vectors = real_encoder.word_vectors(words)
    assert vectors.shape == (len(words), 384) and np.isfinite(vectors).all()
    assert (np.linalg.norm(vectors, axis=1) > 1).all()  # every word got a real vector, none left at silence


def test_text_encoder_load_missing_files_says_how_to_export(tmp_path: Path) -> None:
    with pytest.raises(InvalidBundle, match="lacks model.onnx, tokenizer.json, encoder.json.*exporter text-encoder"):
        TextEncoder.load(tmp_path)


def test_text_frames_computed_in_blocks_equal_all_at_once(real_encoder: TextEncoder) -> None:
    """A long transcript read block by block (as the speech encoder reads it) gives exactly the eager
    frames, and the first block encodes only the windows of its own words."""
    from app.speech.text import TextFrames

    names = "so I think that um we should all go there now because the whole story is not told".split()
    words = [Word(names[i % len(names)], i * 0.4, i * 0.4 + 0.3) for i in range(600)]  # 240 s, 600 words
    n = 4800
    eager = text_frames(words, n, real_encoder)
    calls = []
    forward = real_encoder.forward
    real_encoder.forward = lambda feeds: calls.append(feeds["input_ids"].shape) or forward(feeds)  # type: ignore[method-assign]
    try:
        lazy = TextFrames(words, n, real_encoder)
        first = lazy[0:49].copy()
        assert len(calls) == 1  # one batch of windows for the first 49 frames (2.45 s)
        parts = [first] + [lazy[a : a + 400] for a in range(49, n, 400)]
    finally:
        real_encoder.forward = forward  # type: ignore[method-assign]
    assert np.array_equal(np.concatenate(parts), eager)
    assert np.array_equal(np.asarray(lazy), eager)


def test_vectors_for_more_words_reuse_the_windows_they_share(real_encoder: TextEncoder) -> None:
    """Live input re-plans its windows with each words message: the batches of windows that hold the same
    words are taken from the plan before, not encoded again, and the vectors are exactly a fresh plan's."""
    names = "so I think that we should all go there now because the whole story is not told".split()
    words = [names[i % len(names)] for i in range(1200)]  # about ten windows of 256 tokens
    earlier = real_encoder.lazy_word_vectors(words[:1190], reusable=True)
    earlier.get(np.arange(1190))
    calls = []
    forward = real_encoder.forward
    real_encoder.forward = lambda feeds: calls.append(feeds["input_ids"].shape) or forward(feeds)  # type: ignore[method-assign]
    try:
        later = real_encoder.lazy_word_vectors(words, reuse=earlier).get(np.arange(1200))
        reused = len(calls)
        fresh = real_encoder.lazy_word_vectors(words).get(np.arange(1200))
    finally:
        real_encoder.forward = forward  # type: ignore[method-assign]
    assert np.array_equal(later, fresh)
    assert reused == 1 and len(calls) - reused >= 5  # only the batch with the new words' window ran again


def test_words_that_make_more_tokens_than_speech_holds_are_refused(real_encoder: TextEncoder) -> None:
    """A run of symbols makes a token of each: 3000 of them in 10 s would cost the encoder 25 windows."""
    from app.speech.text import TextFrames, token_budget

    spoken = [Word(w, i * 0.5, i * 0.5 + 0.4) for i, w in enumerate("Я думаю что нам всем следует пойти туда".split())]
    TextFrames(spoken, 80, real_encoder)  # Russian, two words a second: well inside the budget
    symbols = [Word("<" * 99, i * 0.5, i * 0.5 + 0.4) for i in range(20)]
    with pytest.raises(InvalidTranscript, match=f"20 words \\(fillers aside\\) make 1980 sub-word tokens .* more than the {token_budget(10.0)}"):
        TextFrames(symbols, 200, real_encoder)
