"""Speech features for a bundle: the bundle's audio kind and text encoder, normalised by its statistics."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from app.errors import InvalidAudio
from app.inference import GestureModel
from app.inference.bundle import MANIFEST, hash_files
from app.speech.acoustic import mfcc_frames
from app.speech.audio import SAMPLE_RATE, Audio
from app.speech.transcripts import parse_transcript


def _audio(seconds: float = 2.0) -> Audio:
    t = np.arange(int(seconds * SAMPLE_RATE)) / SAMPLE_RATE
    samples = (0.2 * np.sin(2 * np.pi * 220 * t) * (1 + np.sin(2 * np.pi * 2 * t))).astype(np.float32)
    return Audio(samples, SAMPLE_RATE, seconds)


def test_speech_features_shapes_and_normalisation(tiny_bundle: Path) -> None:
    model = GestureModel.load(tiny_bundle)
    audio = _audio(2.03)
    speech = model.speech_features(audio, None)
    assert speech.frames == 41  # ceil(2.03 * 20)
    assert speech.text.shape == (41, 8) and speech.audio.shape == (41, 26)
    assert speech.text.dtype == speech.audio.dtype == np.float32
    np.testing.assert_allclose(speech.audio, mfcc_frames(audio) / 50.0, rtol=1e-5, atol=1e-5)  # tiny stats: std 50


def test_speech_features_no_transcript_is_silence(tiny_bundle: Path) -> None:
    model = GestureModel.load(tiny_bundle)
    speech = model.speech_features(_audio(), None)
    silence = model.text_encoder.silence_vector  # tiny stats: mean 0, std 1
    np.testing.assert_array_equal(speech.text, np.tile(silence, (speech.frames, 1)))


def test_speech_features_words_land_on_their_frames(tiny_bundle: Path) -> None:
    model = GestureModel.load(tiny_bundle)
    transcript = parse_transcript(json.dumps([{"word": "hello", "start": 0.5, "end": 1.0}]))
    speech = model.speech_features(_audio(), transcript)
    silence = model.text_encoder.silence_vector
    spoken = ~np.all(speech.text == silence, axis=1)
    assert spoken[10:20].all() and not spoken[:10].any() and not spoken[20:].any()


def test_speech_features_without_text_uses_zeros(tmp_path: Path) -> None:
    from tests.fixtures.tiny_bundle import build_tiny_bundle

    bundle = build_tiny_bundle(tmp_path, "notext", use_text=False)
    model = GestureModel.load(bundle)
    assert model.text_encoder is None
    speech = model.speech_features(_audio(), parse_transcript('[{"word": "hi", "start": 0, "end": 1}]'))
    assert not speech.text.any()


def test_speech_features_wrong_sample_rate(tiny_bundle: Path) -> None:
    model = GestureModel.load(tiny_bundle)
    with pytest.raises(InvalidAudio, match="16000 Hz"):
        model.speech_features(Audio(np.zeros(8000, np.float32), 8000, 1.0), None)


def test_load_combined_audio_kind(tmp_path: Path) -> None:
    from tests.fixtures.tiny_bundle import build_tiny_bundle

    bundle = build_tiny_bundle(tmp_path, "prosody", audio_kind="mfcc+prosody", audio_dim=28)
    speech = GestureModel.load(bundle).speech_features(_audio(), None)
    assert speech.audio.shape == (40, 28)
    manifest = json.loads((bundle / MANIFEST).read_text())
    assert manifest["files"] == hash_files(bundle, list(manifest["files"]))
