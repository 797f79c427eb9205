"""The reader against BVH as capture and animation tools write it, each style generated here by code.

Every style is printed by ``styled_bvh`` (not by our writer, so these tests do not only check the writer
against itself): CMU / MotionBuilder, Blender (root-only and all-joints transforms, XYZ and ZXY rotation
modes), Mixamo / Truebones (colons in names, six channels everywhere), 3ds Max Biped names with spaces,
and a 69-joint GENEA-release layout; then the textual quirks: tabs, spaces, mixed indentation, CRLF,
trailing spaces, scientific notation, "-0.000000", 120 FPS, zero frames, missing End Sites, and clear
errors for NaNs and short or long frame lines.
"""

from __future__ import annotations

import re
from collections.abc import Sequence

import numpy as np
import pytest

from app.errors import InvalidMotion
from app.motion.bvh import Joint, Motion, Skeleton, read_bvh, write_bvh

POS = ("Xposition", "Yposition", "Zposition")


def rot(order: str) -> tuple[str, ...]:
    return tuple(f"{axis}rotation" for axis in order)


def build(spec: Sequence[tuple[str, str | None, tuple[str, ...]]], *, end_sites: bool = True) -> Skeleton:
    """Joints from (name, parent name, channels); leaves get an End Site unless ``end_sites`` is False."""
    parents = {name: parent for name, parent, _ in spec}
    kids: dict[str | None, list[tuple[str, str | None, tuple[str, ...]]]] = {}
    for entry in spec:
        kids.setdefault(entry[1], []).append(entry)
    ordered: list[tuple[str, str | None, tuple[str, ...]]] = []

    def visit(entry: tuple[str, str | None, tuple[str, ...]]) -> None:  # file (depth-first) order
        ordered.append(entry)
        for child in kids.get(entry[0], []):
            visit(child)

    visit(kids[None][0])
    spec = ordered
    names = [name for name, _, _ in spec]
    joints = []
    for k, (name, parent, channels) in enumerate(spec):
        leaf = name not in parents.values()
        joints.append(
            Joint(
                name=name,
                parent=-1 if parent is None else names.index(parent),
                offset=np.array([0.5 * k, 10.0 + k, -0.25 * k]),
                channels=channels,
                end_site=np.array([0.0, 3.0, 0.0]) if leaf and end_sites else None,
            )
        )
    return Skeleton(joints)


def styled_bvh(
    skeleton: Skeleton,
    values: np.ndarray,
    frame_time: str,
    *,
    indent: str = "\t",
    eol: str = "\n",
    value_format: str = "%.6f",
    trailing: str = "",
    end_site: str = "End Site",
    frames_line: str = "Frames: {n}",
    frame_time_line: str = "Frame Time: {t}",
    separator: str = " ",
    offset_format: str = "%.6f",
) -> str:
    """A BVH text in a given tool's habits (independent of ``write_bvh``)."""
    lines = ["HIERARCHY"]
    children: dict[int, list[int]] = {}
    for i, j in enumerate(skeleton.joints):
        children.setdefault(j.parent, []).append(i)

    def vec(v: np.ndarray) -> str:
        return " ".join(offset_format % x for x in v)

    def emit(index: int, depth: int) -> None:
        j = skeleton.joints[index]
        pad = indent * depth
        lines.append(f"{pad}{'ROOT' if j.parent < 0 else 'JOINT'} {j.name}")
        lines.append(f"{pad}{{")
        lines.append(f"{pad}{indent}OFFSET {vec(j.offset)}")
        lines.append(f"{pad}{indent}CHANNELS {len(j.channels)} {' '.join(j.channels)}")
        for child in children.get(index, []):
            emit(child, depth + 1)
        if j.end_site is not None:
            lines.extend([f"{pad}{indent}{end_site}", f"{pad}{indent}{{", f"{pad}{indent * 2}OFFSET {vec(j.end_site)}"])
            lines.append(f"{pad}{indent}}}")
        lines.append(f"{pad}}}")

    emit(0, 0)
    lines += ["MOTION", frames_line.format(n=len(values)), frame_time_line.format(t=frame_time)]
    lines += [separator.join(value_format % float(x) for x in row) + trailing for row in values]
    return eol.join(lines) + eol


def random_values(skeleton: Skeleton, n_frames: int, seed: int = 0) -> np.ndarray:
    """Rotations within ±180°, positions within ±100 cm, rounded to the 6 decimals the styles print."""
    return np.round(np.random.default_rng(seed).uniform(-180, 180, (n_frames, skeleton.channel_count)), 6)


# ----------------------------------------------------------------------------------------------- styles

# CMU (cgspeed's MotionBuilder conversion): Hips XYZ position + ZYX rotation, "LHipJoint"-style names.
CMU_NAMES = [
    ("Hips", None),
    ("LHipJoint", "Hips"), ("LeftUpLeg", "LHipJoint"), ("LeftLeg", "LeftUpLeg"), ("LeftFoot", "LeftLeg"),
    ("LeftToeBase", "LeftFoot"),
    ("RHipJoint", "Hips"), ("RightUpLeg", "RHipJoint"), ("RightLeg", "RightUpLeg"), ("RightFoot", "RightLeg"),
    ("RightToeBase", "RightFoot"),
    ("LowerBack", "Hips"), ("Spine", "LowerBack"), ("Spine1", "Spine"), ("Neck", "Spine1"), ("Neck1", "Neck"),
    ("Head", "Neck1"),
    ("LeftShoulder", "Spine1"), ("LeftArm", "LeftShoulder"), ("LeftForeArm", "LeftArm"), ("LeftHand", "LeftForeArm"),
    ("LeftFingerBase", "LeftHand"), ("LeftHandIndex1", "LeftFingerBase"), ("LThumb", "LeftHand"),
    ("RightShoulder", "Spine1"), ("RightArm", "RightShoulder"), ("RightForeArm", "RightArm"),
    ("RightHand", "RightForeArm"), ("RightFingerBase", "RightHand"), ("RightHandIndex1", "RightFingerBase"),
    ("RThumb", "RightHand"),
]  # fmt: skip


def cmu_skeleton() -> Skeleton:
    return build([(n, p, POS + rot("ZYX") if p is None else rot("ZYX")) for n, p in CMU_NAMES])


def blender_skeleton(order: str, root_only: bool) -> Skeleton:
    """Blender's exporter: 6 channels on the root (every joint without 'Root Transform Only'), mode order."""
    return build([(n, p, POS + rot(order) if (p is None or not root_only) else rot(order)) for n, p in CMU_NAMES])


def mixamo_skeleton() -> Skeleton:
    names = ["Hips", "Spine", "Spine1", "Spine2", "Neck", "Head", "HeadTop_End"]
    names += [f"{side}{part}" for side in ("Left", "Right") for part in ("Shoulder", "Arm", "ForeArm", "Hand")]
    spec = []
    for name in names:
        if name == "Hips":
            parent = None
        elif name.endswith("Shoulder"):
            parent = "Spine2"
        elif name.startswith(("Left", "Right")):
            side = "Left" if name.startswith("Left") else "Right"
            chain = ["Shoulder", "Arm", "ForeArm", "Hand"]
            parent = side + chain[chain.index(name[len(side) :]) - 1]
        else:
            parent = names[names.index(name) - 1]
        spec.append((f"mixamorig:{name}", None if parent is None else f"mixamorig:{parent}", POS + rot("ZXY")))
    return build(spec)


def biped_skeleton() -> Skeleton:
    """3ds Max Biped names, which hold spaces ("Bip01 L Thigh"), as some Truebones packs ship them."""
    spec = [
        ("Bip01", None, POS + rot("ZXY")),
        ("Bip01 Pelvis", "Bip01", rot("ZXY")),
        ("Bip01 Spine", "Bip01 Pelvis", rot("ZXY")),
        ("Bip01 L Thigh", "Bip01 Pelvis", rot("ZXY")),
        ("Bip01 R Thigh", "Bip01 Pelvis", rot("ZXY")),
    ]
    return build(spec)


def genea_release_skeleton() -> Skeleton:
    """69 joints in the GENEA release layout: Hips (6 ch.), spine, neck, head, arms with four-joint fingers,
    legs; every rotation ZXY, leaves with lowercase "End site" blocks (printed so by the style)."""
    spec: list[tuple[str, str | None, tuple[str, ...]]] = [("Hips", None, POS + rot("ZXY"))]
    chain = ["Spine", "Spine1", "Spine2", "Spine3", "Neck", "Neck1", "Head"]
    parent = "Hips"
    for name in chain:
        spec.append((name, parent, rot("ZXY")))
        parent = name
    for side in ("Right", "Left"):
        parent = "Spine3"
        for part in ("Shoulder", "Arm", "ForeArm", "Hand"):
            spec.append((side + part, parent, rot("ZXY")))
            parent = side + part
        for finger in ("Thumb", "Index", "Middle", "Ring", "Pinky"):
            parent = side + "Hand"
            for k in range(1, 5):
                name = f"{side}Hand{finger}{k}"
                spec.append((name, parent, rot("ZXY")))
                parent = name
        parent = "Hips"
        for part in ("UpLeg", "Leg", "Foot", "ForeFoot", "ToeBase", "Toe"):
            spec.append((side + part, parent, rot("ZXY")))
            parent = side + part
    spec.append(("HeadEnd", "Head", rot("ZXY")))
    return build(spec)


STYLES = {
    # name: (skeleton factory, styled_bvh keyword arguments, frame time text)
    "cmu-motionbuilder": (cmu_skeleton, {"indent": "  ", "eol": "\r\n", "frames_line": "Frames:\t{n}"}, ".0083333"),
    "cmu-tabs": (cmu_skeleton, {"indent": "\t", "frame_time_line": "Frame Time:\t{t}"}, "0.008333"),
    "blender-xyz-root-only": (lambda: blender_skeleton("XYZ", True), {"trailing": " "}, "0.041667"),
    "blender-zxy-all-joints": (lambda: blender_skeleton("ZXY", False), {"trailing": " "}, "0.033333"),
    "blender-yzx-root-only": (lambda: blender_skeleton("YZX", True), {"trailing": " "}, "0.016667"),
    "mixamo-truebones": (mixamo_skeleton, {"indent": "  ", "eol": "\r\n", "value_format": "%.4f"}, "0.033333"),
    "biped-names-with-spaces": (biped_skeleton, {"indent": "    "}, "0.033333"),
    "genea-release": (
        genea_release_skeleton,
        {"end_site": "End site", "offset_format": "%.5f", "value_format": "%r"},
        "0.016667",
    ),
    "mixed-indentation": (cmu_skeleton, {"indent": " \t", "separator": "\t"}, "0.0083333"),
    "scientific-notation": (cmu_skeleton, {"value_format": "%.12e", "offset_format": "%.12e"}, "8.3333e-03"),
    "crlf-trailing-space": (mixamo_skeleton, {"eol": "\r\n", "trailing": " "}, "0.050000"),
    "trailing-tab-and-spaces": (mixamo_skeleton, {"trailing": " \t  "}, "0.050000"),
}


@pytest.mark.parametrize("style", sorted(STYLES))
def test_read_bvh_tool_styles_hierarchy_values_and_round_trip(style: str) -> None:
    factory, options, frame_time = STYLES[style]
    skeleton = factory()
    values = random_values(skeleton, 12)
    text = styled_bvh(skeleton, values, frame_time, **options)
    motion = read_bvh(text)
    assert motion.skeleton.names == skeleton.names
    assert [j.parent for j in motion.skeleton.joints] == [j.parent for j in skeleton.joints]
    assert [j.channels for j in motion.skeleton.joints] == [j.channels for j in skeleton.joints]
    assert [(j.end_site is None) for j in motion.skeleton.joints] == [(j.end_site is None) for j in skeleton.joints]
    for ours, theirs in zip(motion.skeleton.joints, skeleton.joints):
        np.testing.assert_allclose(ours.offset, theirs.offset, atol=1e-6)
    assert motion.frame_time == float(frame_time) and motion.n_frames == 12
    decimals = 4 if options.get("value_format") == "%.4f" else 6
    np.testing.assert_allclose(motion.values, values, atol=0.6 * 10.0**-decimals)
    # Bytes in (as an upload arrives) read the same as the text.
    np.testing.assert_array_equal(read_bvh(text.encode("utf-8")).values, motion.values)


def test_read_bvh_genea_release_layout_has_69_joints_zxy_and_fingers() -> None:
    skeleton = genea_release_skeleton()
    text = styled_bvh(skeleton, random_values(skeleton, 3), "0.016667", end_site="End site", offset_format="%.5f")
    motion = read_bvh(text)
    assert len(motion.skeleton.joints) == 69 and motion.skeleton.channel_count == 6 + 68 * 3
    assert {j.rotation_order for j in motion.skeleton.joints} == {"ZXY"}
    assert "LeftHandPinky4" in motion.skeleton.names and motion.fps == 60.0


@pytest.mark.parametrize(("text", "fps"), [("0.0083333", 120.0), (".0083333", 120.0), ("0.008333", 120.0),
                                           ("0.033333", 30.0), ("0.0333333", 30.0), ("0.041667", 24.0),
                                           ("0.016667", 60.0), ("0.05", 20.0), ("0.01", 100.0)])  # fmt: skip
def test_read_bvh_frame_time_as_printed_gives_the_intended_rate(text: str, fps: float) -> None:
    skeleton = cmu_skeleton()
    motion = read_bvh(styled_bvh(skeleton, random_values(skeleton, 2), text))
    assert motion.frame_time == float(text) and motion.fps == fps


@pytest.mark.parametrize("eol", ["\n", "\r\n"])
@pytest.mark.parametrize("ending", ["", "\n", "\n\n  \n"])
def test_read_bvh_zero_frames_without_motion_lines(eol: str, ending: str) -> None:
    skeleton = blender_skeleton("XYZ", True)
    text = styled_bvh(skeleton, np.zeros((0, skeleton.channel_count)), "0.041667", eol=eol).rstrip("\r\n")
    motion = read_bvh(text + ending.replace("\n", eol))
    assert motion.n_frames == 0 and motion.values.shape == (0, skeleton.channel_count)
    assert motion.frame_time == 0.041667


def test_read_bvh_negative_zero_and_exponents_in_data() -> None:
    skeleton = build([("Hips", None, POS + rot("ZXY")), ("Spine", "Hips", rot("ZXY"))])
    header = styled_bvh(skeleton, np.zeros((0, 9)), "0.05").replace("Frames: 0", "Frames: 2")
    text = header + "-0.000000 1e-05 -1.5E+02 0 -0 +3 .5 -.25 1.\n" + "-0.0 2.5e-3 1E2 -0.000000 0 0 0 0 7\n"
    motion = read_bvh(text)
    np.testing.assert_array_equal(motion.values[0], [0, 1e-05, -150, 0, 0, 3, 0.5, -0.25, 1.0])
    np.testing.assert_array_equal(motion.values[1], [0, 0.0025, 100, 0, 0, 0, 0, 0, 7])
    assert "-0.000000" not in write_bvh(motion)  # and we do not write negative zeros back


def test_read_bvh_joints_without_end_sites() -> None:
    skeleton = build([(n, p, POS + rot("ZYX") if p is None else rot("ZYX")) for n, p in CMU_NAMES], end_sites=False)
    motion = read_bvh(styled_bvh(skeleton, random_values(skeleton, 4), "0.0083333"))
    assert all(j.end_site is None for j in motion.skeleton.joints)
    again = read_bvh(write_bvh(motion))
    assert again.skeleton.same_layout(motion.skeleton) and all(j.end_site is None for j in again.skeleton.joints)


def test_read_bvh_names_with_spaces_are_kept_with_single_spaces() -> None:
    # Reader: a JOINT name runs to the end of its line (or to a "{" on it); runs of blanks become one space.
    skeleton = biped_skeleton()
    text = styled_bvh(skeleton, random_values(skeleton, 2), "0.033333").replace("Bip01 L Thigh", "Bip01  L\tThigh")
    motion = read_bvh(text)
    assert motion.skeleton.names == ("Bip01", "Bip01 Pelvis", "Bip01 Spine", "Bip01 L Thigh", "Bip01 R Thigh")
    brace_on_name_line = text.replace("JOINT Bip01 Spine\n\t\t{\n", "JOINT Bip01 Spine {\n")
    assert brace_on_name_line != text and read_bvh(brace_on_name_line).skeleton.names == motion.skeleton.names


def test_write_bvh_names_with_spaces_become_underscores_for_one_token_consumers() -> None:
    # Writer: three.js BVHLoader, bvh-python and PyMO take the name as one token, so a space would rename
    # (and merge) bones there; we write "_" for each run of blanks and read that back as the name.
    motion = read_bvh(styled_bvh(biped_skeleton(), random_values(biped_skeleton(), 2), "0.033333"))
    text = write_bvh(motion)
    assert "JOINT Bip01_L_Thigh\n" in text and "Bip01 L" not in text
    again = read_bvh(text)
    assert again.skeleton.names == ("Bip01", "Bip01_Pelvis", "Bip01_Spine", "Bip01_L_Thigh", "Bip01_R_Thigh")
    np.testing.assert_allclose(again.values, motion.values, atol=1e-6)


def test_write_bvh_refuses_names_that_collide_once_spaces_become_underscores() -> None:
    skeleton = build([("Bip01", None, POS), ("L Thigh", "Bip01", rot("ZXY")), ("L_Thigh", "Bip01", rot("ZXY"))])
    with pytest.raises(InvalidMotion, match="'L Thigh' and 'L_Thigh'|'L_Thigh' and 'L Thigh'"):
        write_bvh(Motion(skeleton, 0.05, np.zeros((1, 9))))


def test_write_bvh_keeps_colons_in_names() -> None:
    motion = read_bvh(styled_bvh(mixamo_skeleton(), random_values(mixamo_skeleton(), 2), "0.033333"))
    assert read_bvh(write_bvh(motion)).skeleton.names == motion.skeleton.names  # "mixamorig:Hips" etc.


# ----------------------------------------------------------------------------------------------- errors


def _tiny(rows: list[str], eol: str = "\n") -> str:
    skeleton = build([("Hips", None, POS + rot("ZXY")), ("Spine", "Hips", rot("ZXY"))])
    head = styled_bvh(skeleton, np.zeros((0, 9)), "0.05", eol=eol).replace("Frames: 0", f"Frames: {len(rows)}")
    return head + "".join(row + eol for row in rows)


GOOD = "0 90 0 10 20 30 1 2 3"


@pytest.mark.parametrize(
    ("bad", "fragment"),
    [
        ("0 90 0 10 20 30 1 1.#QNAN 3", "line 21: '1.#QNAN' is not a number (a NaN"),
        ("0 90 0 10 20 30 1 -1.#IND 3", "line 21: '-1.#IND' is not a number (a NaN"),
        ("0 90 0 10 20 30 1 1.#INF 3", "line 21: '1.#INF' is not a number (an infinity"),
        ("0 90 0 10 20 30 1 -nan(ind) 3", "line 21: '-nan(ind)' is not a number (a NaN"),
        ("0 90 0 10 20 30 1 1.#QNAN0 3", "it is Spine Xrotation, value 8 of the line"),
        ("0 90 0 10 20 30 1 nan 3", "line 21: Spine Xrotation is nan"),
        ("0 90 0 10 20 30 1 NaN 3", "line 21: Spine Xrotation is nan"),
        ("0 90 0 10 20 -inf 1 2 3", "line 21: Hips Yrotation is -inf"),
        ("0 90 0 10 20 30 1 2", "line 21: 8 values but the hierarchy declares 9 channels"),
        ("0 90 0 10 20 30 1 2 3 4", "line 21: 10 values but the hierarchy declares 9 channels"),
    ],
)
@pytest.mark.parametrize("eol", ["\n", "\r\n"])
def test_read_bvh_bad_frame_line_is_named(bad: str, fragment: str, eol: str) -> None:
    with pytest.raises(InvalidMotion) as info:
        read_bvh(_tiny([GOOD, GOOD, bad, GOOD], eol))
    assert fragment in str(info.value)


def test_read_bvh_every_frame_line_too_long_names_the_first() -> None:
    with pytest.raises(InvalidMotion, match="line 19: 10 values but the hierarchy declares 9 channels"):
        read_bvh(_tiny([GOOD + " 4"] * 3))


def test_read_bvh_nan_line_number_counts_blank_lines() -> None:
    text = _tiny([GOOD, GOOD, "nan 90 0 10 20 30 1 2 3"]).replace(GOOD + "\n", GOOD + "\n\n", 1)
    with pytest.raises(InvalidMotion, match="line 22: Hips Xposition is nan"):
        read_bvh(text)


@pytest.mark.parametrize("encode", [
    pytest.param(lambda text: text.encode("utf-16"), id="UTF-16 with a byte-order mark (Windows 'Unicode')"),
    pytest.param(lambda text: text.replace("\n", "\r").encode(), id="old Mac CR-only line ends"),
    pytest.param(lambda text: text.encode() + b"\x1a", id="DOS end-of-file mark"),
    pytest.param(lambda text: text.encode() + b"\x00" * 37, id="NUL padding after the last line"),
    pytest.param(lambda text: text.replace("MOTION", "Motion").encode(), id="lower-case Motion keyword"),
])
def test_read_bvh_text_layouts_of_other_tools(encode, tmp_path) -> None:  # noqa: ANN001
    text = _tiny([GOOD, GOOD])
    path = tmp_path / "clip.bvh"
    path.write_bytes(encode(text))
    motion = read_bvh(path)
    assert motion.values.tolist() == read_bvh(text).values.tolist() and motion.n_frames == 2


def test_read_bvh_errors_name_the_file(tmp_path) -> None:  # noqa: ANN001
    path = tmp_path / "clip.bvh"
    path.write_text(_tiny([GOOD, "0 90 0 10 20 30 1 2"]))
    with pytest.raises(InvalidMotion, match=f"^{path}: line 20: 8 values"):
        read_bvh(path)


@pytest.mark.parametrize(("edit", "fragment"), [
    (lambda t: t.replace("OFFSET 0.500000 11.000000", "OFFSET nan 11.000000"),
     "line 8: OFFSET is nan 11.000000 -0.250000; it needs finite numbers"),
    (lambda t: t.replace("OFFSET 0.500000 11.000000 -0.250000", "OFFSET 0,5 11,0 -0,25"), "decimal commas?"),
    (lambda t: t.replace(GOOD, GOOD.replace("10 20", "10,5 20"), 1), "decimal commas?"),
    (lambda t: re.sub(r"Frame Time: \S+", "Frame Time: 0,05", t), "got '0,05' (decimal commas?"),
    (lambda t: t.replace("MOTION", "ROOT Prop\n{\n\tOFFSET 0 0 0\n\tCHANNELS 0\n}\nMOTION"), "line 16: a second ROOT"),
])
def test_read_bvh_refusals_say_what_to_change(edit, fragment: str) -> None:  # noqa: ANN001
    text = _tiny([GOOD, GOOD])
    with pytest.raises(InvalidMotion, match=re.escape(fragment)):
        read_bvh(edit(text))


def test_read_bvh_refuses_a_hierarchy_deeper_than_any_rig_clearly() -> None:
    depth = 1100  # a rope or tail of 1100 joints, one inside the other
    text = ("HIERARCHY\nROOT Hips\n{\nOFFSET 0 0 0\nCHANNELS 3 Zrotation Xrotation Yrotation\n"
            + "".join(f"JOINT J{i}\n{{\nOFFSET 0 1 0\nCHANNELS 3 Zrotation Xrotation Yrotation\n" for i in range(depth))
            + "}\n" * (depth + 1) + f"MOTION\nFrames: 1\nFrame Time: 0.05\n{' '.join(['0'] * 3 * (depth + 1))}\n")
    with pytest.raises(InvalidMotion, match="more than 256 joints deep"):
        read_bvh(text)


def test_write_bvh_refuses_a_joint_named_end_as_an_end_site_look_alike() -> None:
    skeleton = build([("Hips", None, POS + rot("ZXY")), ("End", "Hips", rot("ZXY"))])
    motion = read_bvh(styled_bvh(skeleton, np.zeros((1, 9)), "0.05"))
    assert motion.skeleton.names == ("Hips", "End")  # read as a joint
    with pytest.raises(InvalidMotion, match="take it for an End Site; rename the joint"):
        write_bvh(motion)
