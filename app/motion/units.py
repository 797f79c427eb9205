"""The length unit of a BVH file, told from its skeleton, and the motion in centimetres.

Positions, metrics and the BVH the service writes are in centimetres, GENEA's unit. Capture and animation tools
also write metres (Blender's default) and millimetres (Vicon, OptiTrack): read as centimetres, their speeds and
jerks come out 100 or 10 times off, and a corpus that mixes units averages a skeleton of nobody. A person's
rest pose spans from about 40 cm (an upper body) to about 2.5 m (a full body with its arms out), so the
span tells the three apart; the rotations do not depend on the unit.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from app.errors import InvalidMotion
from app.motion.bvh import Motion, Skeleton
from app.motion.kinematics import local_translations

TO_CENTIMETRES = {"m": 100.0, "cm": 1.0, "mm": 0.1}
NAMES = {"m": "metres", "cm": "centimetres", "mm": "millimetres"}
METRES_BELOW = 5.0  # a rest pose this small in centimetres is no person: the file is in metres
MILLIMETRES_ABOVE = 500.0  # and one this large is in millimetres
SMALLEST_SPAN, LARGEST_SPAN = 0.1, 5000.0  # 10 cm in metres, 5 m in millimetres: beyond them, no person at all


def rest_span(motion: Motion) -> float:
    """The rest pose's largest extent along an axis, joints and End Sites, in the file's units: the
    offsets, or the first frame's position channels where a joint has them (exporters that write six
    channels on every joint put the offsets there), from the root at the origin, rotations left out."""
    skeleton = motion.skeleton
    first = motion.values[:1] if motion.n_frames else np.zeros((1, motion.values.shape[1]))  # 'Frames: 0': offsets
    translations = local_translations(Motion(skeleton, motion.frame_time, first))[0]
    points = np.zeros((len(skeleton.joints), 3))
    ends = []
    for i, joint in enumerate(skeleton.joints):
        points[i] = points[joint.parent] + translations[i] if joint.parent >= 0 else 0.0
        if joint.end_site is not None:
            ends.append(points[i] + joint.end_site)
    every = np.vstack([points, *ends]) if ends else points
    return float((every.max(axis=0) - every.min(axis=0)).max())


def length_unit(motion: Motion) -> str:
    """"m", "cm" or "mm": the unit the file's lengths are most likely in; InvalidMotion for a rest pose that is
    no person in any of them (all offsets zero, or kilometres across), whose speeds would mean nothing."""
    span = rest_span(motion)
    if not SMALLEST_SPAN <= span <= LARGEST_SPAN:
        raise InvalidMotion(
            f"the skeleton's rest pose is {span:g} units across, no person in metres, centimetres or millimetres "
            f"({SMALLEST_SPAN:g} m to {LARGEST_SPAN / 1000:g} m); "
            + ("every OFFSET is zero: export the skeleton with its bone lengths" if span == 0 else
               "check the OFFSET lines and the export's scale"))
    if span < METRES_BELOW:
        return "m"
    return "mm" if span > MILLIMETRES_ABOVE else "cm"


def in_centimetres(motion: Motion) -> tuple[Motion, str]:
    """The motion with its offsets, End Sites and position channels in centimetres, and the unit it was in."""
    unit = length_unit(motion)
    if unit == "cm":
        return motion, unit
    scale = TO_CENTIMETRES[unit]
    skeleton = motion.skeleton
    joints = [replace(j, offset=j.offset * scale, end_site=None if j.end_site is None else j.end_site * scale)
              for j in skeleton.joints]
    values = motion.values.copy()
    for i, joint in enumerate(skeleton.joints):
        for axis in joint.position_axes:
            values[:, skeleton.channel_index(i, f"{axis}position")] *= scale
    return Motion(Skeleton(joints), motion.frame_time, values), unit


def converted_note(unit: str, motion: Motion) -> str:
    """What a tool says when it converted a file (``motion`` as it was read)."""
    return (f"its lengths were read as {NAMES[unit]} (a rest pose {rest_span(motion):g} across, no person in "
            f"centimetres) and converted to centimetres")
