"""Our writer's BVH as a real consumer reads it: three.js's BVHLoader, run by node on threejs_bvh_dump.mjs.

Skipped, with the reason, when ``node`` or the ``three`` npm package is absent. three is looked for at
$THREE_PACKAGE_DIR, then ./node_modules/three beside the repo root, then in npm's global root
(``npm install -g three`` is enough). The checks: frame count, frame time (three's keyframe times are
float32(k · frame time), so they are equal only when three parsed our printed frame time to the same double),
bone names and hierarchy, rest offsets and End Sites, and every joint's rotation as a quaternion against
app.motion.rotations.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from functools import cache
from pathlib import Path

import numpy as np
import pytest

from app.motion.bvh import Motion, read_bvh, write_bvh
from app.motion.features import features_to_motion, joint_euler, motion_features
from app.motion.rotations import euler_to_quaternion
from tests.motion.test_bvh_styles import (
    biped_skeleton,
    blender_skeleton,
    mixamo_skeleton,
    random_values,
)

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[1]
SCRIPT = HERE / "threejs_bvh_dump.mjs"


@cache
def _three_dir() -> Path | None:
    candidates = [os.environ.get("THREE_PACKAGE_DIR", ""), str(REPO / "node_modules" / "three")]
    npm = shutil.which("npm")
    if npm:
        try:
            root = subprocess.run([npm, "root", "-g"], capture_output=True, text=True, timeout=60, check=True)
            candidates.append(str(Path(root.stdout.strip()) / "three"))
        except (subprocess.SubprocessError, OSError):
            pass
    for candidate in candidates:
        if candidate and (Path(candidate) / "examples" / "jsm" / "loaders" / "BVHLoader.js").is_file():
            return Path(candidate)
    return None


@pytest.fixture(scope="module")
def three_loader() -> tuple[str, Path]:
    node = shutil.which("node")
    if node is None:
        pytest.skip("node is not installed: the three.js BVHLoader check needs node and the three npm package")
    three = _three_dir()
    if three is None:
        pytest.skip(
            "the three npm package was not found (set THREE_PACKAGE_DIR, or `npm install -g three`): "
            "the three.js BVHLoader check needs it"
        )
    return node, three


def three_parse(loader: tuple[str, Path], text: str, tmp_path: Path) -> dict:
    node, three = loader
    path = tmp_path / "ours.bvh"
    path.write_text(text, encoding="utf-8")
    command = [node, str(SCRIPT), str(three), str(path)]
    done = subprocess.run(command, capture_output=True, text=True, timeout=120, check=False)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout)


def assert_three_agrees(motion: Motion, text: str, parsed: dict) -> None:
    """``motion`` is what our reader makes of ``text``; ``parsed`` what three.js made of it."""
    assert parsed["errors"] == []
    skeleton = motion.skeleton
    bones = parsed["bones"]
    joints = [b for b in bones if b["name"] != "ENDSITE"]
    assert [b["name"] for b in joints] == list(skeleton.names)
    # Hierarchy: the same parent for every joint; End Sites hang off the joints that have them, at their offset.
    parent_names = [None if b["parent"] < 0 else bones[b["parent"]]["name"] for b in joints]
    assert parent_names == [None if j.parent < 0 else skeleton.names[j.parent] for j in skeleton.joints]
    ends = [(bones[b["parent"]]["name"], b["position"]) for b in bones if b["name"] == "ENDSITE"]
    expected = [(j.name, j.end_site) for j in skeleton.joints if j.end_site is not None]
    assert [name for name, _ in ends] == [name for name, _ in expected]
    for (_, got), (_, want) in zip(ends, expected):
        np.testing.assert_allclose(got, want, atol=1e-4)
    for bone, joint in zip(joints, skeleton.joints):
        np.testing.assert_allclose(bone["position"], joint.offset, atol=1e-4)
    # Frames and frame time: times are float32(k * frame_time) exactly when three read the same frame time.
    tracks = {t["name"]: t for t in parsed["tracks"]}
    times = np.asarray(tracks[f"{skeleton.names[0]}.quaternion"]["times"], dtype=np.float32)
    assert times.size == motion.n_frames
    np.testing.assert_array_equal(times, (np.arange(motion.n_frames) * motion.frame_time).astype(np.float32))
    assert parsed["duration"] == pytest.approx((motion.n_frames - 1) * motion.frame_time, rel=1e-6)
    # Rotations: three composes the channel quaternions in file order, which is BVH's intrinsic convention.
    for index, joint in enumerate(skeleton.joints):
        track = tracks[f"{joint.name}.quaternion"]
        assert len(track["times"]) == motion.n_frames
        theirs = np.asarray(track["values"]).reshape(-1, 4)  # x y z w
        angles, order = joint_euler(motion, index)
        ours = np.roll(euler_to_quaternion(angles, order), -1, axis=1)  # w x y z -> x y z w
        dots = np.abs(np.sum(theirs * ours, axis=1))
        assert dots.min() >= 1 - 1e-6, f"{joint.name}: three.js rotation differs from ours"
        positions = np.asarray(tracks[f"{joint.name}.position"]["values"]).reshape(-1, 3)
        want = np.repeat(joint.offset[None, :], motion.n_frames, axis=0)
        for axis in joint.position_axes:
            want[:, "XYZ".index(axis)] += motion.values[:, skeleton.channel_index(index, f"{axis}position")]
        np.testing.assert_allclose(positions, want, rtol=1e-6, atol=1e-4)  # float32 in three


def test_threejs_reads_our_genea_bvh(three_loader, genea_motion: Motion, tmp_path: Path) -> None:
    text = write_bvh(genea_motion)
    assert_three_agrees(read_bvh(text), text, three_parse(three_loader, text, tmp_path))


@pytest.mark.parametrize("fps", [20, 30, 60])
def test_threejs_reads_our_generated_bvh_at_each_output_rate(
    three_loader, genea_motion: Motion, tmp_path: Path, fps: int
) -> None:
    template = Motion(genea_motion.skeleton, genea_motion.frame_time, genea_motion.values[:1])
    features = motion_features(genea_motion)  # (200, 45) at 20 FPS, as the generator makes them
    motion = features_to_motion(features, template, out_fps=fps)
    text = write_bvh(motion)
    assert f"Frame Time: {1 / fps!r}\n" in text or f"Frame Time: {1 / fps:.6f}\n" in text
    again = read_bvh(text)
    assert again.frame_time == 1 / fps and again.fps == fps
    assert_three_agrees(again, text, three_parse(three_loader, text, tmp_path))


def test_threejs_reads_our_bvh_of_other_tools_layouts(three_loader, tmp_path: Path) -> None:
    # Blender XYZ with 6 channels on every joint, colons (Mixamo) and spaces (Biped, written as "_") in names.
    for skeleton in (blender_skeleton("XYZ", False), mixamo_skeleton(), biped_skeleton()):
        text = write_bvh(Motion(skeleton, 1 / 120, random_values(skeleton, 5)))
        assert_three_agrees(read_bvh(text), text, three_parse(three_loader, text, tmp_path))
