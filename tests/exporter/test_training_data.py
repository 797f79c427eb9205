"""Segments for training: context, previous poses and the inside-the-clip mask line up as at inference."""

from __future__ import annotations

import numpy as np

from exporter.model import ModelConfig
from exporter.training_data import Clip, SegmentSampler


def _clip(frames: int) -> Clip:
    t = np.arange(frames, dtype=np.float32)[:, None]
    return Clip("c", text=np.repeat(t, 4, 1), audio=np.repeat(t, 26, 1), motion=np.repeat(t, 45, 1))


def test_segment_sampler_context_and_mask_at_the_clip_start() -> None:
    config = ModelConfig(text_dim=4)
    sampler = SegmentSampler([_clip(100)], config, frames=40, hop=40)
    batch = sampler.batch([0])  # the segment that starts at frame 0
    context = config.past + 40 + config.future - 1
    assert batch.text.shape == (1, context, 4) and batch.inside.shape == (1, context, 1)
    inside = batch.inside[0, :, 0].numpy()
    assert (inside[: config.past] == 0).all() and (inside[config.past :] == 1).all()
    assert (batch.text[0, : config.past] == 0).all()  # zero padding = the mean of normalised features
    assert batch.text[0, config.past, 0] == 0.0 and batch.text[0, config.past + 5, 0] == 5.0
    assert (batch.previous == 0).all()  # before the clip: the mean pose


def test_segment_sampler_mask_at_the_clip_end() -> None:
    config = ModelConfig(text_dim=4)
    sampler = SegmentSampler([_clip(80)], config, frames=40, hop=40)
    batch = sampler.batch([1])  # frames 40..79, context runs 19 frames past the end
    inside = batch.inside[0, :, 0].numpy()
    assert inside.sum() == config.past + 40 and (inside[-(config.future - 1) :] == 0).all()
    assert batch.previous[0].reshape(3, 45)[:, 0].tolist() == [37.0, 38.0, 39.0]  # oldest first
