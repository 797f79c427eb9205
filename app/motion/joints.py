"""The joints the model drives and how to find them in a skeleton by name."""

from __future__ import annotations

from collections.abc import Sequence

from app.errors import InvalidMotion
from app.motion.bvh import Skeleton

# Model frame rate. app.speech.audio owns FPS; this copy keeps app.motion free of the audio stack's imports,
# and tests/motion/test_joints.py checks that both agree.
FPS = 20

# The paper's 15 upper-body joints of the Trinity / GENEA 2020 skeleton (no fingers, no legs), in feature
# order: joint i occupies features [3i, 3i+3).
UPPER_BODY_JOINTS: tuple[str, ...] = (
    "Spine",
    "Spine1",
    "Spine2",
    "Spine3",
    "Neck",
    "Neck1",
    "Head",
    "RightShoulder",
    "RightArm",
    "RightForeArm",
    "RightHand",
    "LeftShoulder",
    "LeftArm",
    "LeftForeArm",
    "LeftHand",
)


def select_joints(skeleton: Skeleton, names: Sequence[str] = UPPER_BODY_JOINTS) -> tuple[int, ...]:
    """Indices of ``names`` in ``skeleton``; raises InvalidMotion listing every missing joint at once."""
    lookup = {name: i for i, name in enumerate(skeleton.names)}
    missing = [name for name in names if name not in lookup]
    if missing:
        raise InvalidMotion(
            f"the BVH skeleton lacks joint(s) {', '.join(missing)}; the model needs {', '.join(names)} "
            f"(found: {', '.join(skeleton.names)})",
            missing=missing,
        )
    return tuple(lookup[name] for name in names)
