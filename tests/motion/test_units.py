"""app.motion.units: the unit of a BVH file told from its skeleton, and the motion in centimetres."""

from __future__ import annotations

import numpy as np
import pytest

from app.errors import InvalidMotion
from app.motion.bvh import Joint, Motion, Skeleton
from app.motion.kinematics import joint_positions
from app.motion.units import in_centimetres, length_unit, rest_span


def scaled(motion: Motion, scale: float) -> Motion:
    joints = [Joint(j.name, j.parent, j.offset * scale, j.channels, None if j.end_site is None else j.end_site * scale)
              for j in motion.skeleton.joints]
    values = motion.values.copy()
    for i, joint in enumerate(motion.skeleton.joints):
        for axis in joint.position_axes:
            values[:, motion.skeleton.channel_index(i, f"{axis}position")] *= scale
    return Motion(Skeleton(joints), motion.frame_time, values)


def test_the_real_genea_take_is_centimetres_and_its_metres_and_millimetres_are_converted(genea_motion: Motion) -> None:
    assert length_unit(genea_motion) == "cm" and 150 < rest_span(genea_motion) < 250
    reference = joint_positions(genea_motion, hip_centred=False)
    for scale, unit in ((0.01, "m"), (10.0, "mm")):
        converted, found = in_centimetres(scaled(genea_motion, scale))
        assert found == unit
        np.testing.assert_allclose(joint_positions(converted, hip_centred=False), reference, atol=1e-9)
        np.testing.assert_allclose(converted.values, genea_motion.values, atol=1e-9)  # rotations untouched too
    same, found = in_centimetres(genea_motion)
    assert same is genea_motion and found == "cm"


def test_offsets_written_as_position_channels_are_measured_too(genea_motion: Motion) -> None:
    """Exporters that write six channels on every joint may leave OFFSET at 0 and put the bone in the channels."""
    skeleton = genea_motion.skeleton
    joints, columns = [], []
    for i, j in enumerate(skeleton.joints):
        rotations = [c for c in j.channels if c.endswith("rotation")]
        joints.append(Joint(j.name, j.parent, np.zeros(3), ("Xposition", "Yposition", "Zposition", *rotations),
                            None if j.end_site is None else j.end_site / 100))
        position = genea_motion.values[:, skeleton.channel_slice(i)][:, :3] if j.position_axes else \
            np.tile(j.offset, (genea_motion.n_frames, 1))
        columns += [position / 100, genea_motion.values[:, [skeleton.channel_index(i, c) for c in rotations]]]
    in_metres = Motion(Skeleton(joints), genea_motion.frame_time, np.hstack(columns))
    assert length_unit(in_metres) == "m"
    assert rest_span(in_centimetres(in_metres)[0]) == pytest.approx(rest_span(genea_motion), rel=0.05)


@pytest.mark.parametrize(("scale", "fragment"), [
    (0.0, "is 0 units across, no person in metres, centimetres or millimetres (0.1 m to 5 m); every OFFSET is zero"),
    (1e-4, "no person in metres, centimetres or millimetres"),  # a 1.7-cm 'person' in metres
    (1e5, "check the OFFSET lines and the export's scale"),  # kilometres in millimetres
])
def test_a_rest_pose_of_no_person_in_any_unit_is_refused(upper_body, make_smooth_motion, scale: float,  # noqa: ANN001
                                                         fragment: str) -> None:
    motion = make_smooth_motion(upper_body(), n_frames=10, fps=20)
    assert length_unit(motion) == "cm"
    with pytest.raises(InvalidMotion, match=fragment.replace("(", r"\(").replace(")", r"\)")):
        length_unit(scaled(motion, scale))


def test_a_motion_without_frames_is_measured_by_its_offsets(upper_body, make_smooth_motion) -> None:  # noqa: ANN001
    motion = make_smooth_motion(upper_body(), n_frames=10, fps=20)
    empty = Motion(motion.skeleton, motion.frame_time, motion.values[:0])
    assert rest_span(empty) == pytest.approx(rest_span(Motion(motion.skeleton, motion.frame_time,
                                                              np.zeros_like(motion.values[:1]))))
