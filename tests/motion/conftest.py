"""Small skeletons and motions built by the suite itself (the real GENEA file only via ``genea_dir``)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from app.motion.bvh import Joint, Motion, Skeleton, read_bvh
from app.motion.joints import UPPER_BODY_JOINTS

ZXY = ("Zrotation", "Xrotation", "Yrotation")
ROOT6 = ("Xposition", "Yposition", "Zposition", *ZXY)

# (name, parent name, offset) of an upper-body skeleton shaped like GENEA's, plus one undriven leg joint.
_UPPER = [
    ("Hips", None, (0.0, 90.0, 0.0)),
    ("Spine", "Hips", (0.0, 13.2, -1.6)),
    ("Spine1", "Spine", (0.0, 8.6, 0.0)),
    ("Spine2", "Spine1", (0.0, 8.6, 0.0)),
    ("Spine3", "Spine2", (0.0, 8.6, 0.0)),
    ("Neck", "Spine3", (0.0, 11.1, 1.1)),
    ("Neck1", "Neck", (0.0, 7.1, 0.0)),
    ("Head", "Neck1", (0.0, 7.1, 0.0)),
    ("RightShoulder", "Spine3", (-0.01, 7.9, 5.2)),
    ("RightArm", "RightShoulder", (-18.4, 0.0, 0.0)),
    ("RightForeArm", "RightArm", (-29.1, 0.0, 0.0)),
    ("RightHand", "RightForeArm", (-24.7, 0.0, 0.0)),
    ("LeftShoulder", "Spine3", (0.01, 7.9, 5.2)),
    ("LeftArm", "LeftShoulder", (18.4, 0.0, 0.0)),
    ("LeftForeArm", "LeftArm", (29.1, 0.0, 0.0)),
    ("LeftHand", "LeftForeArm", (24.7, 0.0, 0.0)),
    ("RightUpLeg", "Hips", (-9.0, 0.0, 0.0)),
]


def upper_body_skeleton(order: str = "ZXY") -> Skeleton:
    """A 17-joint skeleton with the model's 15 joints; every rotation channel in ``order``."""
    rot = tuple(f"{a}rotation" for a in order)
    names = [n for n, _, _ in _UPPER]
    joints = []
    for name, parent, offset in _UPPER:
        leaf = name in ("Head", "RightHand", "LeftHand", "RightUpLeg")
        joints.append(
            Joint(
                name=name,
                parent=-1 if parent is None else names.index(parent),
                offset=np.array(offset),
                channels=(("Xposition", "Yposition", "Zposition") + rot) if parent is None else rot,
                end_site=np.array([0.0, 5.0, 0.0]) if leaf else None,
            )
        )
    assert [j.name for j in joints][1:16] == list(UPPER_BODY_JOINTS)
    return Skeleton(joints)


def smooth_motion(skeleton: Skeleton, n_frames: int, fps: float, seed: int = 0, amplitude: float = 40.0) -> Motion:
    """Slow sinusoids on every channel (degrees or cm), so resampling and FK have something smooth to do."""
    rng = np.random.default_rng(seed)
    t = np.arange(n_frames)[:, None] / fps
    freq = rng.uniform(0.1, 0.8, skeleton.channel_count)
    phase = rng.uniform(0, 2 * np.pi, skeleton.channel_count)
    values = amplitude * np.sin(2 * np.pi * freq * t + phase)
    return Motion(skeleton=skeleton, frame_time=1.0 / fps, values=values)


@pytest.fixture
def upper_body() -> Callable[..., Skeleton]:
    return upper_body_skeleton


@pytest.fixture
def make_smooth_motion() -> Callable[..., Motion]:
    return smooth_motion


@pytest.fixture(scope="session")
def genea_motion(genea_dir: Path) -> Motion:
    return read_bvh(genea_dir / "sample_genea2020_skeleton.bvh")
