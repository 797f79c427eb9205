"""What the service writes: the training skeleton's channel order and an exact frame time at 20, 30 and 60 FPS."""

from __future__ import annotations

import re

import numpy as np
import pytest

from app.motion.bvh import Joint, Motion, Skeleton, read_bvh, write_bvh
from app.motion.features import features_to_motion, motion_features
from app.motion.joints import UPPER_BODY_JOINTS
from app.motion.resample import resample_count


def _template(upper_body, order: str) -> Motion:
    """An upper-body template whose root lists positions Z X Y and rotations in ``order`` (not GENEA's)."""
    base = upper_body(order)
    rot = tuple(f"{a}rotation" for a in order)
    root = ("Zposition", "Xposition", "Yposition", *rot)
    joints = [Joint(j.name, j.parent, j.offset, root if j.parent < 0 else j.channels, j.end_site) for j in base.joints]
    skeleton = Skeleton(joints)
    values = np.random.default_rng(3).uniform(-30, 30, (1, skeleton.channel_count))
    return Motion(skeleton, 1 / 20, values)


def _channels_lines(text: str) -> list[str]:
    return re.findall(r"^\s*CHANNELS .*$", text, flags=re.MULTILINE)


@pytest.mark.parametrize("order", ["ZXY", "XYZ", "YZX"])
@pytest.mark.parametrize("fps", [20, 30, 60])
def test_write_bvh_of_features_keeps_template_channels_and_exact_frame_time(upper_body, make_smooth_motion,
                                                                           order: str, fps: int) -> None:  # fmt: skip
    template = _template(upper_body, order)
    source = make_smooth_motion(template.skeleton, 41, 20)
    features = motion_features(source)
    text = write_bvh(features_to_motion(features, template, out_fps=fps))
    assert _channels_lines(text) == _channels_lines(write_bvh(template))  # the training skeleton's order
    frame_time = re.search(r"^Frame Time: (\S+)$", text, flags=re.MULTILINE).group(1)
    assert float(frame_time) == 1 / fps  # exact: the shortest text that parses back to 1/fps
    again = read_bvh(text)
    assert again.frame_time == 1 / fps and again.fps == fps
    assert again.n_frames == resample_count(41, 20, fps) == (41 - 1) * fps // 20 + 1
    assert again.duration - again.frame_time == pytest.approx(40 / 20)  # same last frame time at every rate
    # The driven joints come back as the features (up to the 6 printed decimals); 60 -> 20 keeps every third
    # frame, which holds the 20 FPS pose exactly (slerp at fraction 0).
    if fps in (20, 60):
        np.testing.assert_allclose(motion_features(again), features, atol=1e-6)


@pytest.mark.parametrize("fps", [24, 25, 30, 50, 60, 120, 100, 48, 90])
def test_write_bvh_frame_time_is_exact_for_common_rates(upper_body, make_smooth_motion, fps: int) -> None:
    motion = make_smooth_motion(upper_body(), 3, fps)
    text = write_bvh(motion)
    printed = re.search(r"^Frame Time: (\S+)$", text, flags=re.MULTILINE).group(1)
    assert float(printed) == 1 / fps and "e" not in printed.lower()
    assert read_bvh(text).fps == fps


def test_features_to_motion_uses_the_model_joints_only(upper_body) -> None:
    template = _template(upper_body, "XYZ")
    features = np.zeros((5, 3 * len(UPPER_BODY_JOINTS)))
    motion = features_to_motion(features, template)
    leg = template.skeleton.index("RightUpLeg")
    np.testing.assert_array_equal(motion.joint_values(leg), np.repeat(template.joint_values(leg), 5, axis=0))
    root = motion.joint_values(0)
    np.testing.assert_array_equal(root, np.repeat(template.joint_values(0), 5, axis=0))  # root keeps rest values


@pytest.mark.parametrize("decimals", [6, None, 2])
def test_format_frames_with_constant_channels_equals_formatting_every_value(decimals: int | None) -> None:
    """Constant channels are written into the line template: the text is what formatting each value gives."""
    from app.motion.bvh import _format_frames

    rng = np.random.default_rng(1)
    values = rng.normal(0, 90, (9, 7))
    values[:, [0, 3, 6]] = [12.5, -0.0, 1e-9]  # constant columns, one of them negative zero
    fmt = "%r" if decimals is None else f"%.{decimals}f"
    expected = "".join(" ".join(fmt % (float(v) + 0.0) for v in row) + "\n" for row in values)
    assert _format_frames(values, decimals) == expected
    assert _format_frames(np.full((3, 2), 5.0), decimals) == (" ".join([fmt % 5.0] * 2) + "\n") * 3  # all constant
