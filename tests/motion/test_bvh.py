"""BVH reading and writing: layout, channel orders, exact counts and times, clear errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from app.errors import InvalidMotion
from app.motion.bvh import Joint, Motion, Skeleton, read_bvh, write_bvh
from app.motion.features import joint_euler

TINY = """HIERARCHY
ROOT Hips
{
\tOFFSET 1.0 2.0 3.0
\tCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
\tJOINT Spine
\t{
\t\tOFFSET 0.0 10.0 0.0
\t\tCHANNELS 3 Zrotation Xrotation Yrotation
\t\tEnd Site
\t\t{
\t\t\tOFFSET 0.0 5.0 0.0
\t\t}
\t}
}
MOTION
Frames: 2
Frame Time: 0.016667
0 90 0 10 20 30 1 2 3
0.5 90.5 0.5 -10 -20 -30 4 5 6
"""


def _rotation_matrices(motion: Motion) -> np.ndarray:
    out = []
    for i in range(len(motion.skeleton.joints)):
        angles, order = joint_euler(motion, i)
        out.append(Rotation.from_euler(order, angles, degrees=True).as_matrix())
    return np.stack(out, axis=1)


def test_read_bvh_tiny_hierarchy_and_values() -> None:
    motion = read_bvh(TINY)
    hips, spine = motion.skeleton.joints
    assert (hips.name, hips.parent, spine.name, spine.parent) == ("Hips", -1, "Spine", 0)
    np.testing.assert_array_equal(hips.offset, [1, 2, 3])
    assert hips.end_site is None and spine.end_site.tolist() == [0, 5, 0]
    assert hips.rotation_order == "ZXY" and hips.position_axes == "XYZ"
    assert motion.skeleton.channel_count == 9 and motion.n_frames == 2
    assert motion.frame_time == 0.016667 and motion.fps == 60.0
    np.testing.assert_array_equal(motion.values[1], [0.5, 90.5, 0.5, -10, -20, -30, 4, 5, 6])
    assert motion.skeleton.channel_index(1, "Xrotation") == 7


def test_read_bvh_accepts_path_bytes_crlf_spaces_and_trailing_blank_lines(tmp_path: Path) -> None:
    messy = TINY.replace("\t", "    ").replace("End Site", "End site").replace("\n", "\r\n") + "\r\n\r\n  \r\n"
    path = tmp_path / "messy.bvh"
    path.write_bytes(messy.encode())
    for source in (path, str(path), messy.encode(), messy):
        motion = read_bvh(source)
        np.testing.assert_array_equal(motion.values, read_bvh(TINY).values)
        assert motion.skeleton.joints[1].end_site is not None


def test_write_bvh_round_trip_exact_count_time_and_layout() -> None:
    motion = read_bvh(TINY)
    text = write_bvh(motion)
    assert text.startswith("HIERARCHY\nROOT Hips\n{\n\tOFFSET 1.000000 2.000000 3.000000\n")
    assert "\tJOINT Spine\n\t{\n" in text and "\t\tEnd Site\n\t\t{\n\t\t\tOFFSET" in text
    assert "MOTION\nFrames: 2\nFrame Time: 0.016667\n" in text
    again = read_bvh(text)
    assert again.n_frames == 2 and again.frame_time == motion.frame_time
    np.testing.assert_allclose(again.values, motion.values, atol=1e-6)
    assert write_bvh(again) == text  # the writer is a fixed point after one round


@pytest.mark.parametrize("frame_time", [1 / 60, 1 / 30, 0.05, 1 / 24, 0.0333333, 1 / 7])
def test_write_bvh_frame_time_round_trips_exactly(upper_body, make_smooth_motion, frame_time: float) -> None:
    motion = make_smooth_motion(upper_body(), 5, 1 / frame_time)
    motion.frame_time = frame_time
    again = read_bvh(write_bvh(motion))
    assert again.frame_time == frame_time and again.n_frames == 5


def test_write_bvh_exact_mode_keeps_every_bit(upper_body, make_smooth_motion) -> None:
    motion = make_smooth_motion(upper_body(), 7, 60)
    again = read_bvh(write_bvh(motion, decimals=None))
    np.testing.assert_array_equal(again.values, motion.values)


@pytest.mark.parametrize("order", ["XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX"])
def test_read_bvh_other_channel_orders_and_six_channels_everywhere(order: str) -> None:
    rot = tuple(f"{a}rotation" for a in order)
    pos = ("Zposition", "Xposition", "Yposition")  # position order need not be XYZ either
    skeleton = Skeleton(
        [
            Joint("Root", -1, np.zeros(3), pos + rot),
            Joint("Child", 0, np.array([0.0, 1.0, 0.0]), rot + pos, end_site=np.array([0.0, 1.0, 0.0])),
        ]
    )
    values = np.random.default_rng(1).uniform(-170, 170, (4, 12))
    motion = Motion(skeleton, 1 / 30, values)
    again = read_bvh(write_bvh(motion))
    assert [j.channels for j in again.skeleton.joints] == [pos + rot, rot + pos]
    assert again.skeleton.joints[1].rotation_order == order
    np.testing.assert_allclose(again.values, values, atol=1e-6)


def test_read_bvh_partial_channels_and_lowercase_names() -> None:
    text = TINY.replace("CHANNELS 3 Zrotation Xrotation Yrotation", "CHANNELS 2 zrotation XROTATION")
    text = text.replace("10 20 30 1 2 3", "10 20 30 1 2").replace("-10 -20 -30 4 5 6", "-10 -20 -30 4 5")
    motion = read_bvh(text)
    assert motion.skeleton.joints[1].channels == ("Zrotation", "Xrotation")
    angles, order = joint_euler(motion, 1)
    assert order == "ZXY" and angles[0].tolist() == [1, 2, 0]


def test_read_write_read_genea_same_rotations(genea_motion: Motion) -> None:
    assert len(genea_motion.skeleton.joints) == 57 and genea_motion.n_frames == 200
    assert genea_motion.frame_time == 0.05 and genea_motion.skeleton.joints[0].rotation_order == "ZXY"
    again = read_bvh(write_bvh(genea_motion))
    assert again.skeleton.same_layout(genea_motion.skeleton)
    for a, b in zip(again.skeleton.joints, genea_motion.skeleton.joints):
        np.testing.assert_allclose(a.offset, b.offset, atol=1e-6)
        assert (a.end_site is None) == (b.end_site is None)
    diff = Rotation.from_matrix(_rotation_matrices(again).reshape(-1, 3, 3)) * Rotation.from_matrix(
        _rotation_matrices(genea_motion).reshape(-1, 3, 3)
    ).inv()
    assert diff.magnitude().max() <= 1e-4
    np.testing.assert_array_equal(read_bvh(write_bvh(again)).values, again.values)  # then identical


@pytest.mark.parametrize(
    ("text", "fragment"),
    [
        (TINY.replace("Frames: 2", "Frames: 3"), "'Frames:' says 3 but the file has 2 frame lines starting at line 19"),
        (TINY.replace("Frames: 2", "Frames: 1"), "'Frames:' says 1 but the file has 2"),
        (TINY.replace("4 5 6", "4 5"), "line 20: 8 values but the hierarchy declares 9 channels"),
        (TINY.replace("4 5 6", "4 five 6"), "line 20: 'five' is not a number"),
        (TINY.replace("0.5 90.5", "nan 90.5"), "non-finite"),
        (TINY.replace("Frames: 2", "Frames: two"), "line 17: 'Frames:' must be a whole number"),
        (TINY.replace("Frame Time: 0.016667", "Frame Time: 0"), "line 18: 'Frame Time:' must be a positive"),
        (TINY.replace("Frame Time: 0.016667", "Frame Tim: 0.01"), "expected 'Frames: N' then 'Frame Time: T'"),
        (TINY.replace("Frame Time: 0.016667", "Frame Time: 33.3333"), "it looks like milliseconds: write seconds"),
        (TINY.replace("Frame Time: 0.016667", "Frame Time: 1e7"), "captured at 1 to 10000 frames a second"),
        (TINY.replace("Frame Time: 0.016667", "Frame Time: 4.9e-324"), "captured at 1 to 10000 frames a second"),
        (TINY.replace("CHANNELS 3 Zrotation", "CHANNELS \u00b3 Zrotation"), "line 9: CHANNELS must be followed by a count"),
        (TINY.replace("MOTION", "MOTON"), "no MOTION line"),
        (TINY.replace("HIERARCHY", "HIERARCH"), "line 1: a BVH file must start with HIERARCHY"),
        (TINY.replace("\tOFFSET 0.0 10.0 0.0", "\tOFFSET 0.0 ten 0.0"), "line 8: OFFSET needs 3 numbers"),
        (TINY.replace("CHANNELS 3 Zrotation", "CHANNELS 3 Wrotation"), "line 9: CHANNELS 3 must list"),
        (TINY.replace("\t}\n}\nMOTION", "\t}\nMOTION"), "unexpected end of HIERARCHY"),
        (TINY.replace("\tJOINT Spine", "\tJOINT Hips"), "joint name 'Hips' is used twice"),
        (TINY.replace("\tJOINT Spine", "\tBONE Spine"), "line 6: expected JOINT, End Site or '}', found 'BONE'"),
    ],
)
def test_read_bvh_malformed_raises_invalid_motion(text: str, fragment: str) -> None:
    with pytest.raises(InvalidMotion) as info:
        read_bvh(text)
    assert fragment in str(info.value)


def test_read_bvh_missing_file_is_invalid_motion(tmp_path: Path) -> None:
    with pytest.raises(InvalidMotion, match="cannot read BVH file"):
        read_bvh(tmp_path / "absent.bvh")


def test_motion_rejects_values_of_the_wrong_width() -> None:
    skeleton = read_bvh(TINY).skeleton
    with pytest.raises(InvalidMotion, match=r"expected \(frames, 9\)"):
        Motion(skeleton, 0.05, np.zeros((3, 8)))


def test_read_bvh_error_line_numbers_count_blank_lines_before_data() -> None:
    text = TINY.replace("Frame Time: 0.016667\n", "Frame Time: 0.016667\n\n\n").replace("4 5 6", "4 5 x")
    with pytest.raises(InvalidMotion, match="line 22: 'x' is not a number"):
        read_bvh(text)


def test_read_bvh_zero_frames() -> None:
    text = TINY.split("Frames:")[0] + "Frames: 0\nFrame Time: 0.05\n"
    motion = read_bvh(text)
    assert motion.values.shape == (0, 9)
    assert read_bvh(write_bvh(motion)).n_frames == 0


def test_write_bvh_refuses_non_finite_values() -> None:
    motion = read_bvh(TINY)
    motion.values[1, 4] = np.inf
    with pytest.raises(InvalidMotion, match="non-finite"):
        write_bvh(motion)
