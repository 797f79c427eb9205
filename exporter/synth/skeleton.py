"""The demo corpus skeleton: GENEA 2020 / Trinity joint names, ZXY channels, offsets in cm.

Hand-written (not read from any file) so the corpus can be rebuilt anywhere. Offsets are rounded,
plausible values for an adult of about 1.8 m, close to the Trinity skeleton: the character faces +Z,
Y is up, its right side is -X. Fingers are left out: the model never drives them.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from app.motion.bvh import Joint, Skeleton

ROOT_CHANNELS = ("Xposition", "Yposition", "Zposition", "Zrotation", "Xrotation", "Yrotation")
ROTATION_CHANNELS = ("Zrotation", "Xrotation", "Yrotation")
EULER_ORDER = "ZXY"
HIP_HEIGHT = 92.0  # cm; carried by the root's position channels (its OFFSET is zero, see below)

# (name, parent name, offset, end site offset or None), parents before children, depth first:
# this is also the order of the joints' channels in every frame.
_HIERARCHY: tuple[tuple[str, str | None, tuple[float, float, float], tuple[float, float, float] | None], ...] = (
    # Root OFFSET zero: readers disagree on whether position channels add to it, so they cannot disagree here.
    ("Hips", None, (0.0, 0.0, 0.0), None),
    ("Spine", "Hips", (0.0, 13.0, -1.6), None),
    ("Spine1", "Spine", (0.0, 8.6, 0.0), None),
    ("Spine2", "Spine1", (0.0, 8.6, 0.0), None),
    ("Spine3", "Spine2", (0.0, 8.6, 0.0), None),
    ("Neck", "Spine3", (0.0, 11.0, 1.1), None),
    ("Neck1", "Neck", (0.0, 7.0, 0.0), None),
    ("Head", "Neck1", (0.0, 7.0, 0.0), (0.0, 17.0, 2.0)),
    ("RightShoulder", "Spine3", (-1.0, 8.0, 4.5), None),
    ("RightArm", "RightShoulder", (-17.5, 0.0, 0.0), None),
    ("RightForeArm", "RightArm", (-28.5, 0.0, 0.0), None),
    ("RightHand", "RightForeArm", (-25.0, 0.0, 0.0), (-18.0, 0.0, 0.0)),
    ("LeftShoulder", "Spine3", (1.0, 8.0, 4.5), None),
    ("LeftArm", "LeftShoulder", (17.5, 0.0, 0.0), None),
    ("LeftForeArm", "LeftArm", (28.5, 0.0, 0.0), None),
    ("LeftHand", "LeftForeArm", (25.0, 0.0, 0.0), (18.0, 0.0, 0.0)),
    ("RightUpLeg", "Hips", (-10.0, 0.0, 0.0), None),
    ("RightLeg", "RightUpLeg", (0.0, -42.0, 0.0), None),
    ("RightFoot", "RightLeg", (0.0, -44.5, 0.0), None),
    ("RightToeBase", "RightFoot", (0.0, -4.0, 14.0), (0.0, 0.0, 5.0)),
    ("LeftUpLeg", "Hips", (10.0, 0.0, 0.0), None),
    ("LeftLeg", "LeftUpLeg", (0.0, -42.0, 0.0), None),
    ("LeftFoot", "LeftLeg", (0.0, -44.5, 0.0), None),
    ("LeftToeBase", "LeftFoot", (0.0, -4.0, 14.0), (0.0, 0.0, 5.0)),
)

JOINT_NAMES: tuple[str, ...] = tuple(entry[0] for entry in _HIERARCHY)

# Rest pose in degrees per joint as (Z, X, Y), the channel order. Arms hang by the sides (not a T-pose):
# the right arm's bone points along -X, so +Z swings it down; the left arm mirrors (Z and Y negated).
# Elbows are bent a little forward (+Y on the right forearm), the head looks straight ahead.
REST_POSE: dict[str, tuple[float, float, float]] = {
    "Spine": (0.0, 3.0, 0.0),
    "Neck": (0.0, 6.0, 0.0),
    "Head": (0.0, -9.0, 0.0),
    "RightArm": (78.0, 0.0, 6.0),
    "RightForeArm": (0.0, 0.0, 18.0),
    "LeftArm": (-78.0, 0.0, -6.0),
    "LeftForeArm": (0.0, 0.0, -18.0),
}


def demo_skeleton() -> Skeleton:
    """Build the corpus skeleton with app.motion's dataclasses."""
    index = {name: i for i, name in enumerate(JOINT_NAMES)}
    joints = [
        Joint(
            name=name,
            parent=-1 if parent is None else index[parent],
            offset=np.asarray(offset, dtype=np.float64),
            channels=ROOT_CHANNELS if parent is None else ROTATION_CHANNELS,
            end_site=None if end is None else np.asarray(end, dtype=np.float64),
        )
        for name, parent, offset, end in _HIERARCHY
    ]
    return Skeleton(joints=joints)


def rest_angles(names: Sequence[str] = JOINT_NAMES) -> np.ndarray:
    """(joints, 3) rest rotations in degrees, (Z, X, Y) per joint."""
    return np.array([REST_POSE.get(name, (0.0, 0.0, 0.0)) for name in names], dtype=np.float64)


def mirror(angles: tuple[float, float, float]) -> tuple[float, float, float]:
    """Right-side (Z, X, Y) rotation → the left side's: mirroring across the YZ plane negates Z and Y."""
    z, x, y = angles
    return (-z, x, -y)
