"""The model's joint list and selecting it by name."""

from __future__ import annotations

import pytest

from app.errors import InvalidMotion
from app.motion.bvh import Motion
from app.motion.joints import FPS, UPPER_BODY_JOINTS, driven_joints, select_joints


def test_upper_body_joints_are_the_papers_fifteen() -> None:
    assert len(UPPER_BODY_JOINTS) == 15 and len(set(UPPER_BODY_JOINTS)) == 15
    assert UPPER_BODY_JOINTS[0] == "Spine" and UPPER_BODY_JOINTS[-1] == "LeftHand"


def test_fps_matches_the_audio_side() -> None:
    audio = pytest.importorskip("app.speech.audio")
    assert audio.FPS == FPS == 20


def test_select_joints_on_genea_skeleton(genea_motion: Motion) -> None:
    indices = select_joints(genea_motion.skeleton)
    assert [genea_motion.skeleton.joints[i].name for i in indices] == list(UPPER_BODY_JOINTS)


def test_select_joints_names_every_missing_joint(upper_body) -> None:
    skeleton = upper_body()
    skeleton.joints[2].name = "Chest"  # Spine1
    skeleton.joints[11].name = "RHand"  # RightHand
    skeleton.__post_init__()
    with pytest.raises(InvalidMotion, match="lacks joint\\(s\\) Spine1, RightHand") as info:
        select_joints(skeleton)
    assert info.value.extra["missing"] == ["Spine1", "RightHand"]


def test_select_joints_points_to_names_that_differ_by_case_or_rig_prefix(upper_body) -> None:
    skeleton = upper_body()
    skeleton.joints[1].name = "mixamorig:Spine"
    skeleton.joints[2].name = "spine1"
    skeleton.__post_init__()
    with pytest.raises(InvalidMotion, match="Close names found: mixamorig:Spine for Spine, spine1 for Spine1. "
                                            "Names are matched exactly, case included: rename"):
        select_joints(skeleton)


@pytest.mark.parametrize("prefixed", ["Character1_RightArm", "Bip01 RightArm", "Rig.RightArm", "Armature|RightArm"])
def test_select_joints_points_past_motionbuilder_and_max_prefixes(upper_body, prefixed: str) -> None:
    skeleton = upper_body()
    skeleton.joints[skeleton.index("RightArm")].name = prefixed
    skeleton.__post_init__()
    with pytest.raises(InvalidMotion, match=f"Close names found: {prefixed} for RightArm\\."):
        select_joints(skeleton)


def test_select_joints_does_not_call_a_longer_name_close(upper_body) -> None:
    skeleton = upper_body()
    skeleton.joints[skeleton.index("RightArm")].name = "RightArmRoll"
    skeleton.__post_init__()
    with pytest.raises(InvalidMotion) as refused:
        select_joints(skeleton)
    assert "Close names" not in str(refused.value)


def test_driven_joints_need_all_three_rotation_channels(upper_body) -> None:
    skeleton = upper_body()
    assert driven_joints(skeleton) == select_joints(skeleton)
    elbow = skeleton.index("RightForeArm")
    skeleton.joints[elbow].channels = ("Yrotation",)  # a hinge, as some rigs export elbows
    skeleton.__post_init__()
    with pytest.raises(InvalidMotion, match=r"RightForeArm \(Yrotation\) lack rotation channels.*Zrotation on each"):
        driven_joints(skeleton)
