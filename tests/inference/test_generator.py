"""The autoregressive loop: deterministic per seed, streamed lazily, denormalised, fed its own poses."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from app.inference import GestureModel, SpeechFeatures
from app.inference.generator import correlated, noise_for


@pytest.fixture
def model(tiny_bundle: Path) -> GestureModel:
    return GestureModel.load(tiny_bundle)


def _speech(model: GestureModel, frames: int = 40, seed: int = 0) -> SpeechFeatures:
    rng = np.random.default_rng(seed)
    dims = model.manifest["features"]
    text = rng.standard_normal((frames, dims["text_dim"]), dtype=np.float32)
    audio = rng.standard_normal((frames, dims["audio_dim"]), dtype=np.float32)
    return SpeechFeatures(text, audio, frames / model.fps)


def test_generate_all_same_seed_same_frames(model: GestureModel) -> None:
    speech = _speech(model)
    first, second = model.generate_all(speech, seed=7), model.generate_all(speech, seed=7)
    assert first.shape == (40, 45) and first.dtype == np.float64
    np.testing.assert_array_equal(first, second)


def test_generate_all_other_seed_other_frames(model: GestureModel) -> None:
    speech = _speech(model)
    difference = np.abs(model.generate_all(speech, seed=7) - model.generate_all(speech, seed=8))
    assert difference.mean() > 1e-3


class Counting:
    """Wraps a session so a test sees when the loop actually runs it."""

    def __init__(self, session, key: str, calls: dict[str, int]) -> None:  # noqa: ANN001
        self._run, self._key, self._calls = session.run, key, calls

    def run(self, *args, **kwargs):  # noqa: ANN002, ANN003, ANN201
        self._calls[self._key] += 1
        return self._run(*args, **kwargs)


@pytest.fixture
def frame_by_frame(tmp_path: Path) -> GestureModel:
    """The tiny bundle as exported before pose_rollout.onnx: the decoder runs once per frame."""
    from tests.fixtures.tiny_bundle import build_tiny_bundle

    return GestureModel.load(build_tiny_bundle(tmp_path, rollout=False))


def test_generate_streams_block_by_block(model: GestureModel) -> None:
    calls = {"encoder": 0, "rollout": 0}
    model._encoder, model._rollout = Counting(model._encoder, "encoder", calls), Counting(model._rollout, "rollout", calls)
    blocks = model.generate(_speech(model, frames=30), seed=1, block=10)  # encoder blocks [0, 20), [20, 30)
    assert calls == {"encoder": 0, "rollout": 0}  # lazy: nothing before the first block is asked for
    first = next(blocks)
    assert first.shape == (10, 45)
    assert calls == {"encoder": 1, "rollout": 1}  # the first poses are out before the others are computed
    next(blocks)
    assert calls == {"encoder": 1, "rollout": 2}
    rest = list(blocks)
    assert [len(b) for b in rest] == [10] and calls == {"encoder": 2, "rollout": 3}


def test_generate_frame_by_frame_streams_block_by_block(frame_by_frame: GestureModel) -> None:
    model, calls = frame_by_frame, {"encoder": 0, "decoder": 0}
    assert model._rollout is None
    model._encoder, model._decoder = Counting(model._encoder, "encoder", calls), Counting(model._decoder, "decoder", calls)
    blocks = model.generate(_speech(model, frames=30), seed=1, block=10)
    first = next(blocks)
    assert first.shape == (10, 45) and calls == {"encoder": 1, "decoder": 10}
    rest = list(blocks)
    assert [len(b) for b in rest] == [10, 10] and calls == {"encoder": 2, "decoder": 30}


def test_rollout_gives_the_per_frame_loop_exactly(model: GestureModel, frame_by_frame: GestureModel) -> None:
    """Same weights (same seed), the loop in one Scan per block or one call per frame: the same bits."""
    speech = _speech(model, frames=95)
    for block in (1, 7, 40):
        np.testing.assert_array_equal(
            np.concatenate(list(model.generate(speech, seed=4, block=block))),
            np.concatenate(list(frame_by_frame.generate(speech, seed=4, block=block))),
        )


def test_generate_matches_numpy_rollout(model: GestureModel, tiny_bundle: Path) -> None:
    """The loop feeds back normalised poses, oldest first, from the mean pose, and denormalises with scale."""
    import onnx
    from onnx import numpy_helper

    a = numpy_helper.to_array(onnx.load(tiny_bundle / "speech_encoder.onnx").graph.initializer[0])
    b = numpy_helper.to_array(onnx.load(tiny_bundle / "pose_decoder.onnx").graph.initializer[0])
    speech = _speech(model, frames=12)
    x = np.concatenate([speech.text, speech.audio, noise_for(3, 12, model.noise_dim)], axis=1)
    encoded = np.tanh(x @ a)
    motion = model.manifest["normalisation"]["motion"]
    previous = np.zeros(3 * 45, np.float32)  # tiny bundle: mean_pose == motion mean → zeros normalised
    expected = []
    for t in range(12):
        pose = np.tanh(np.concatenate([encoded[t], previous]) @ b)
        previous = np.concatenate([previous[45:], pose])
        expected.append(pose * np.asarray(motion["scale"]) + np.asarray(motion["mean"]))
    np.testing.assert_allclose(model.generate_all(speech, seed=3), np.array(expected), atol=1e-5)


def test_generate_empty_speech_yields_nothing(model: GestureModel) -> None:
    empty = SpeechFeatures(np.zeros((0, 8), np.float32), np.zeros((0, 26), np.float32), 0.0)
    assert list(model.generate(empty, seed=0)) == []
    assert model.generate_all(empty, seed=0).shape == (0, 45)


def test_noise_for_is_the_contract_draw() -> None:
    expected = np.random.default_rng(5).standard_normal((10, 4), dtype=np.float32)
    np.testing.assert_array_equal(noise_for(5, 10, 4), expected)


def test_correlated_noise_drifts_with_unit_variance() -> None:
    white = np.random.default_rng(0).standard_normal((20_000, 3), dtype=np.float32)
    noise = correlated(white, 0.9)
    assert noise.std(axis=0) == pytest.approx([1.0] * 3, abs=0.05)  # each frame still a standard normal
    lag1 = (noise[1:] * noise[:-1]).mean(axis=0) / noise.var(axis=0)
    assert lag1 == pytest.approx([0.9] * 3, abs=0.02)
    assert np.abs(np.diff(noise, axis=0)).mean() < 0.5 * np.abs(np.diff(white, axis=0)).mean()  # it drifts
    np.testing.assert_array_equal(noise[0], white[0])  # the stationary start
    np.testing.assert_array_equal(correlated(white, 0.0), white)  # bundles from before the setting
    np.testing.assert_array_equal(noise_for(5, 10, 4, 0.9), correlated(noise_for(5, 10, 4), 0.9))


def test_correlated_noise_continues_from_the_last_row() -> None:
    """Live input makes the noise in pieces; the pieces must be the one offline draw."""
    white = np.random.default_rng(1).standard_normal((50, 4), dtype=np.float32)
    whole = correlated(white, 0.8)
    first = correlated(white[:17], 0.8)
    rest = correlated(white[17:], 0.8, last=first[-1])
    np.testing.assert_allclose(np.concatenate([first, rest]), whole, rtol=0, atol=1e-6)
    batched = correlated(np.stack([white, white[::-1]]), 0.8)  # time is axis -2, whatever comes before it
    np.testing.assert_allclose(batched[0], whole, atol=1e-6)
