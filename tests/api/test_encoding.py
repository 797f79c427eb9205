"""FrameEncoder (incremental, by frame or block) agrees with app.motion's whole-array resampling and BVH angles."""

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


@pytest.mark.parametrize("fps", [15, 20, 24, 60])
@pytest.mark.parametrize("rotation", ["euler", "expmap", "quaternion"])
def test_encoding_in_blocks_equals_frame_by_frame(model: GestureModel, fps: int, rotation: str) -> None:
    """Blocks of any size (what a stream pushes) give exactly the frames of one-by-one pushing."""
    x = _features(47)
    options = GestureOptions(fps=fps, rotation=rotation, positions=True)
    one = FrameEncoder(model, len(x), options)
    by_frame = [obj for row in x for obj in one.push(row)]
    blocks = FrameEncoder(model, len(x), options)
    by_block, start = [], 0
    for size in (1, 5, 2, 16, 3, 20):  # uneven blocks that end mid-span
        by_block += blocks.push(x[start : start + size])
        start += size
    assert start == len(x) and blocks.finish() == []
    assert len(by_block) == len(by_frame) == one.total
    for a, b in zip(by_block, by_frame):
        assert a["index"] == b["index"] and a["time"] == b["time"]
        np.testing.assert_allclose(a["rotations"], b["rotations"], atol=2e-6)
        np.testing.assert_allclose(a["positions"], b["positions"], atol=2e-6)


def test_event_json_writes_frames_exactly_as_json_dumps() -> None:
    """The fast frame path gives the bytes of json.dumps, including -0.0, tiny and huge values, positions."""
    from app.encoding import dumps, event_json

    rng = np.random.default_rng(3)
    values = [-0.0, 0.0, 1e-7, -1e-7, 123456.789012, 1e20, -3.5, 0.1 + 0.2, 180.0]
    for index in (0, 7, 12345):
        rotations = np.round(np.concatenate([values, rng.normal(0, 90, 36)]), 6).tolist()
        frame = {"type": "frame", "index": index, "time": round(index / 30, 6), "rotations": rotations}
        assert event_json(frame) == dumps(frame)
        frame["positions"] = np.round(rng.normal(0, 50, (15, 3)), 6).tolist()
        assert event_json(frame) == dumps(frame)
    for other in ({"type": "end", "frame_count": 3}, {"type": "frame", "index": 1, "time": 0.0, "rotations": [],
                                                       "extra": 1}):
        assert event_json(other) == dumps(other)


def test_bvh_and_frames_hold_the_same_last_pose_to_the_end_of_the_audio(model: GestureModel) -> None:
    """At 60 FPS, 41 model frames of 2.05 s resample to 121 frames; the audio needs 123, the last two held, alike
    in the BVH (bvh_text) and the frames of JSON, streams and live (FrameEncoder.finish)."""
    from app.encoding import bvh_text
    from app.motion.bvh import read_bvh

    x = _features()
    frames = FrameEncoder(model, len(x), GestureOptions(fps=60, rotation="euler"), duration=2.05).encode_all(x)
    motion = read_bvh(bvh_text(model, x, 60, 2.05))
    assert len(frames) == motion.n_frames == 123
    skeleton = motion.skeleton
    columns = [skeleton.channel_index(skeleton.index(j), c) for j in model.joints
               for c in skeleton.joints[skeleton.index(j)].channels if c.endswith("rotation")]
    np.testing.assert_allclose(motion.values[:, columns], np.array([f["rotations"] for f in frames]), atol=1e-4)
    assert frames[-1]["rotations"] == frames[-2]["rotations"] == frames[-3]["rotations"] != frames[-4]["rotations"]
