"""pose_rollout.onnx: the decoder's loop as one Scan, built from the decoder graph itself."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import onnx
import onnxruntime as ort
import pytest

from exporter.rollout import pose_rollout
from tests.fixtures.tiny_bundle import build_tiny_bundle


@pytest.fixture
def tiny_bundle(tmp_path: Path) -> Path:
    return build_tiny_bundle(tmp_path)


def test_rollout_state_is_the_last_previous_poses(tiny_bundle: Path) -> None:
    """``last`` is what the per-frame loop's history holds after the block: the block's last k poses."""
    session = ort.InferenceSession(pose_rollout(onnx.load(tiny_bundle / "pose_decoder.onnx")).SerializeToString(),
                                   providers=["CPUExecutionProvider"])
    speech = np.random.default_rng(0).standard_normal((5, 16), dtype=np.float32)
    previous = np.random.default_rng(1).standard_normal((1, 135), dtype=np.float32)
    poses, last = session.run(["poses", "last"], {"speech": speech, "previous": previous})
    assert poses.shape == (5, 45) and last.shape == (1, 135)
    np.testing.assert_array_equal(last[0], poses[-3:].ravel())
    short, short_last = session.run(["poses", "last"], {"speech": speech[:1], "previous": previous})
    np.testing.assert_array_equal(short_last[0], np.concatenate([previous[0, 45:], short[0]]))


def test_decoder_without_a_pose_output_is_refused(tiny_bundle: Path) -> None:
    decoder = onnx.load(tiny_bundle / "pose_decoder.onnx")
    decoder.graph.output[0].name = "angles"
    with pytest.raises(ValueError, match="pose"):
        pose_rollout(decoder)
