"""FrameEncoder (incremental, per frame) agrees with app.motion's whole-array resampling and BVH angles."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from app.encoding import FrameEncoder
from app.inference.generator import GestureModel
from app.motion.features import features_to_euler
from app.motion.resample import resample_expmap
from app.service import GestureOptions


@pytest.fixture(scope="module")
def model(model_store: Path) -> GestureModel:
    return GestureModel.load(model_store / "tiny")


def _features(n: int = 41) -> np.ndarray:
    rng = np.random.default_rng(0)
    return np.cumsum(rng.normal(0, 0.3, (n, 45)), axis=0)  # wanders past π: exercises continuity


@pytest.mark.parametrize("fps", [20, 30, 60])
def test_encoding_expmap_matches_motion_resample(model: GestureModel, fps: int) -> None:
    x = _features()
    frames = FrameEncoder(model, len(x), GestureOptions(fps=fps, rotation="expmap")).encode_all(x)
    expected = resample_expmap(x, 20, fps)
    np.testing.assert_allclose(np.array([f["rotations"] for f in frames]), expected, atol=1e-5)
    assert [f["index"] for f in frames] == list(range(len(expected)))


def test_encoding_euler_matches_bvh_angles(model: GestureModel) -> None:
    x = _features()
    frames = FrameEncoder(model, len(x), GestureOptions(rotation="euler")).encode_all(x)
    expected = features_to_euler(x, model.template, model.joints)
    np.testing.assert_allclose(np.array([f["rotations"] for f in frames]), expected, atol=1e-4)


def test_encoding_push_emits_each_frame_when_its_sources_exist(model: GestureModel) -> None:
    x = _features(5)
    encoder = FrameEncoder(model, len(x), GestureOptions(fps=60, rotation="quaternion"))
    counts = [len(encoder.push(row)) for row in x]
    assert counts == [1, 3, 3, 3, 3] and encoder.finish() == []  # 13 = (5 - 1) · 3 + 1
