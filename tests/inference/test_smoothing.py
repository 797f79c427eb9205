"""Output smoothing: the same frames whatever the pieces, in the offline rollout and in live input."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from app.errors import InvalidBundle
from app.inference import GestureModel
from app.inference.bundle import MANIFEST, verify_bundle
from app.inference.live import LiveGenerator
from app.inference.smoothing import Smoother, gaussian_kernel
from app.settings import DEFAULT_MODEL_STORE
from benchmarks.timing import speechlike
from tests.fixtures.tiny_bundle import build_tiny_bundle
from tests.inference.test_live import WORDS, offline


def reference(poses: np.ndarray, sigma: float) -> np.ndarray:
    """The Gaussian over the whole sequence at once, the ends repeated: what the pieces must add up to."""
    kernel = gaussian_kernel(sigma)
    r = len(kernel) // 2
    padded = np.concatenate([np.repeat(poses[:1], r, axis=0), poses, np.repeat(poses[-1:], r, axis=0)])
    return np.stack([np.convolve(padded[:, d], kernel[::-1], mode="valid") for d in range(poses.shape[1])], axis=1)


@pytest.mark.parametrize("pieces", [[50], [1] * 50, [2, 0, 3, 40, 5], [3, 47]])
def test_pieces_give_the_whole_sequence_smoothed(pieces: list[int]) -> None:
    poses = np.random.default_rng(0).standard_normal((50, 4))
    smoother = Smoother(0.75, 4)
    out, start = [], 0
    for n in pieces:
        sent = smoother.push(poses[start : start + n])
        assert len(sent) <= n  # never more than came in: blocks stay within their size
        out.append(sent)
        start += n
    out.append(smoother.finish())
    np.testing.assert_allclose(np.concatenate(out), reference(poses, 0.75), atol=1e-12)


def test_smoothing_takes_out_the_tremble_and_keeps_the_motion() -> None:
    t = np.arange(400) / 20.0
    slow = np.sin(2 * np.pi * 0.5 * t)[:, None]  # a gesture's half-second rhythm
    tremble = 0.05 * np.random.default_rng(1).standard_normal((400, 1))
    smooth = reference(slow + tremble, 0.75)
    assert np.abs(np.diff(smooth, n=3, axis=0)).mean() < 0.3 * np.abs(np.diff(slow + tremble, n=3, axis=0)).mean()
    assert np.abs(smooth - slow).max() < 0.1  # the gesture itself is kept


def test_no_smoothing_passes_poses_through() -> None:
    poses = np.random.default_rng(2).standard_normal((7, 3))
    smoother = Smoother(0.0, 3)
    assert smoother.push(poses) is poses and len(smoother.finish()) == 0
    short = Smoother(1.0, 3)  # fewer frames than the radius: all of them at the end
    assert len(short.push(poses[:2])) == 0
    np.testing.assert_allclose(short.finish(), reference(poses[:2], 1.0), atol=1e-12)


@pytest.fixture(scope="module")
def smoothing_bundle(tmp_path_factory: pytest.TempPathFactory) -> Path:
    bundle = build_tiny_bundle(tmp_path_factory.mktemp("store"), "smooth")
    manifest = json.loads((bundle / MANIFEST).read_text())
    (bundle / MANIFEST).write_text(json.dumps(manifest | {"smoothing_sigma": 1.0}))
    return bundle


def test_the_offline_rollout_is_smoothed(smoothing_bundle: Path, tmp_path: Path) -> None:
    model = GestureModel.load(smoothing_bundle)
    raw_bundle = build_tiny_bundle(tmp_path, "smooth")  # the same graphs without the setting
    expected, _ = offline(GestureModel.load(raw_bundle), speechlike(7.0, 16000, 1), 16000, seed=3)
    got, _ = offline(model, speechlike(7.0, 16000, 1), 16000, seed=3)
    np.testing.assert_allclose(got, reference(expected, 1.0), atol=1e-9)
    blocks = list(model.generate(model.features_from_frames(np.zeros((90, 8), np.float32),
                                                            np.zeros((90, 26), np.float32), 4.5), seed=1, block=7))
    assert sum(len(b) for b in blocks) == 90 and all(0 < len(b) <= 7 for b in blocks)


def test_live_input_gives_the_smoothed_offline_frames(tmp_path: Path) -> None:
    """The default bundle with smoothing switched on: live frames equal the smoothed offline rollout."""
    shutil.copytree(DEFAULT_MODEL_STORE / "text-encoders", tmp_path / "text-encoders")
    bundle = Path(shutil.copytree(DEFAULT_MODEL_STORE / "demo", tmp_path / "demo"))
    manifest = json.loads((bundle / MANIFEST).read_text())
    (bundle / MANIFEST).write_text(json.dumps(manifest | {"smoothing_sigma": 1.0}))
    model = GestureModel.load(bundle)
    expected, pcm = offline(model, speechlike(7.3, 22050, 1), 22050, seed=4)
    live = LiveGenerator(model, 4, sample_rate=22050, channels=1, encoding="pcm_s16le", max_seconds=60, max_words=100)
    live.add_words(WORDS)
    raw, step = pcm.tobytes(), 2205 * 2 + 1
    got = [live.add_audio(raw[i : i + step]) for i in range(0, len(raw), step)] + [live.finish()]
    assert len(got[-1]) >= 3  # the last frames wait for the end of the audio
    np.testing.assert_allclose(np.concatenate(got), expected, atol=1e-5, rtol=0)


@pytest.mark.parametrize("sigma", [-0.5, 6.0, "1", True])
def test_a_bad_smoothing_setting_is_refused(tmp_path: Path, sigma: object) -> None:
    bundle = build_tiny_bundle(tmp_path, "bad")
    manifest = json.loads((bundle / MANIFEST).read_text())
    (bundle / MANIFEST).write_text(json.dumps(manifest | {"smoothing_sigma": sigma}))
    with pytest.raises(InvalidBundle, match="smoothing_sigma must be a number of frames"):
        verify_bundle(bundle)
