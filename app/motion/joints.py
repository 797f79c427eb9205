"""The joints the model drives and how to find them in a skeleton by name."""

from __future__ import annotations

import re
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
        near = {name: close for name in missing if (close := _near_name(name, skeleton.names))}
        hint = f" Close names found: {', '.join(f'{c} for {n}' for n, c in list(near.items())[:6])}." if near else ""
        raise InvalidMotion(
            f"the BVH skeleton lacks joint(s) {', '.join(missing)}; the model needs {', '.join(names)} "
            f"(found: {', '.join(skeleton.names)}).{hint} Names are matched exactly, case included: rename the "
            "joints in the BVH files, or retarget the motion onto a skeleton with these joints",
            missing=missing,
        )
    return tuple(lookup[name] for name in names)


def _near_name(name: str, names: Sequence[str]) -> str | None:
    """A joint named like ``name`` but for case or a rig prefix: "mixamorig:Spine", "Bip01|Spine",
    "Character1_Spine" (MotionBuilder), "Bip01 Spine" (3ds Max Biped), "spine"."""
    for candidate in names:
        bare = _RIG_PREFIX.sub("", candidate)
        if bare.lower() == name.lower():
            return candidate
    return None


# Everything up to the last ':' or '|', or a leading word that ends in '_', ' ' or '.' ("Character1_").
_RIG_PREFIX = re.compile(r"^(?:.*[:|]|[^_ .]+[_ .])")


def driven_joints(skeleton: Skeleton, names: Sequence[str] = UPPER_BODY_JOINTS) -> tuple[int, ...]:
    """``select_joints``, each joint checked to have three rotation channels: the model sets all three angles."""
    indices = select_joints(skeleton, names)
    partial = [skeleton.joints[i] for i in indices if len(skeleton.joints[i].rotation_order) != 3]
    if partial:
        listed = ", ".join(f"{j.name} ({' '.join(j.channels) or 'no channels'})" for j in partial)
        raise InvalidMotion(f"joint(s) {listed} lack rotation channels: the model drives all three rotation axes "
                            "of each of its joints; export the BVH with Xrotation, Yrotation and Zrotation on each")
    return indices
