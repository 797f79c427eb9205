"""exporter stats: corpus motion statistics with the evaluation's own metrics."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from exporter.metrics import acceleration, jerk, speed
from exporter.stats import HUMAN, corpus_statistics
from exporter.synth import synth_corpus
from exporter.synth.speech import espeak_path


def test_speed_acceleration_and_jerk_of_a_known_motion() -> None:
    """A point on a circle of radius r at ω rad/s: speed rω, acceleration rω², jerk rω³."""
    fps, r, w = 200.0, 10.0, 2.0
    t = np.arange(2000) / fps
    p = np.stack([r * np.cos(w * t), r * np.sin(w * t), 0 * t], axis=-1)[:, None, :]
    assert speed(p, fps) == pytest.approx(r * w, rel=1e-3)
    assert acceleration(p, fps) == pytest.approx(r * w**2, rel=1e-3)
    assert jerk(p, fps) == pytest.approx(r * w**3, rel=1e-2)


def test_the_demo_corpus_moves_like_conversational_motion(tmp_path: Path) -> None:
    """The corpus the default bundle is trained on (espeak-ng speech, as .ci/run installs it)."""
    if espeak_path() is None:
        pytest.skip("espeak-ng is not installed (apt-get install espeak-ng); the corpus is made with it")
    synth_corpus(tmp_path / "corpus", minutes=2, seed=3, speech="espeak")
    table = corpus_statistics(tmp_path / "corpus")
    assert table["clips"] == 2
    for name, (low, high) in HUMAN.items():  # a little slack: two minutes of one seed
        assert 0.9 * low <= table[name]["mean"] <= 1.1 * high, (name, table[name])


def test_a_motion_file_it_cannot_use_is_an_error_naming_the_file_not_a_traceback(tmp_path: Path,
                                                                                capsys: pytest.CaptureFixture[str]) -> None:
    from exporter.__main__ import main

    one_frame = tmp_path / "one_frame.bvh"
    one_frame.write_text("HIERARCHY\nROOT Hips\n{\n\tOFFSET 0 0 0\n\tCHANNELS 3 Zrotation Xrotation Yrotation\n}\n"
                         "MOTION\nFrames: 1\nFrame Time: 0.05\n0 0 0\n")
    assert main(["stats", str(one_frame)]) == 2
    error = capsys.readouterr().err
    assert error.startswith(f"error: {one_frame}: ") and "Traceback" not in error
    no_motion, no_frames = tmp_path / "no_motion.bvh", tmp_path / "no_frames.bvh"
    hierarchy = one_frame.read_text().split("MOTION")[0].replace("OFFSET 0 0 0", "OFFSET 0 90 0")
    no_motion.write_text(hierarchy)
    no_frames.write_text(hierarchy + "MOTION\nFrames: 0\nFrame Time: 0.05\n")
    for path in (no_motion, no_frames):
        assert main(["stats", str(path)]) == 2
        error = capsys.readouterr().err
        assert error.startswith(f"error: {path}: ") and error.count(str(path)) == 1 and "Traceback" not in error


def test_a_corpus_in_metres_or_millimetres_is_measured_in_centimetres(tmp_path: Path,
                                                                    capsys: pytest.CaptureFixture[str]) -> None:
    """The same take written in metres (Blender's default) and millimetres (Vicon) gives the centimetre figures,
    says it converted, and a broken file or a Mac's "._" file beside them stops nothing."""
    from app.motion.bvh import Motion, Skeleton, read_bvh, write_bvh
    from exporter.__main__ import main

    if espeak_path() is None:
        pytest.skip("espeak-ng is not installed (apt-get install espeak-ng); the corpus is made with it")
    synth_corpus(tmp_path / "corpus", minutes=1, seed=3, speech="espeak")
    motion_dir = tmp_path / "corpus" / "Motion"
    (clip,) = sorted(motion_dir.glob("*.bvh"))
    take = read_bvh(clip)
    centimetres = corpus_statistics(clip)
    for unit, scale in (("metres", 0.01), ("millimetres", 10.0)):
        joints = [type(j)(j.name, j.parent, j.offset * scale, j.channels,
                          None if j.end_site is None else j.end_site * scale) for j in take.skeleton.joints]
        values = take.values.copy()
        values[:, :3] *= scale  # the root's position channels
        scaled = tmp_path / f"{unit}.bvh"
        scaled.write_text(write_bvh(Motion(Skeleton(joints), take.frame_time, values), decimals=None))
        table = corpus_statistics(scaled)
        for name in HUMAN:
            assert table[name]["mean"] == pytest.approx(centimetres[name]["mean"], rel=1e-6), (unit, name)
        assert f"read as {unit}" in table["notes"][0]["note"]
    (motion_dir / f"._{clip.name}").write_bytes(b"\x00\x05\x16\x07Mac OS X")  # Finder metadata, not a BVH
    (tmp_path / "corpus" / "Audio" / f"._{clip.stem}.wav").write_bytes(b"\x00\x05\x16\x07")
    assert main(["stats", str(tmp_path / "corpus")]) == 0
    assert "1 clips of" in capsys.readouterr().out


def test_a_take_whose_driven_joint_lacks_rotations_is_refused_as_dataset_refuses_it(tmp_path: Path) -> None:
    from app.motion.bvh import Joint, Motion, Skeleton, read_bvh, write_bvh
    from exporter.errors import ExporterError

    synth_corpus(tmp_path / "corpus", minutes=0.1, seed=6, clip_seconds=6, speech="builtin")
    (clip,) = sorted((tmp_path / "corpus" / "Motion").glob("*.bvh"))
    motion = read_bvh(clip)
    elbow = motion.skeleton.index("RightForeArm")
    columns = motion.skeleton.channel_slice(elbow)
    keep = [c for c in range(motion.skeleton.channel_count) if not columns.start <= c < columns.stop - 1]
    joints = [Joint(j.name, j.parent, j.offset, j.channels[-1:] if i == elbow else j.channels, j.end_site)
              for i, j in enumerate(motion.skeleton.joints)]  # a hinge elbow: one rotation channel
    clip.write_text(write_bvh(Motion(Skeleton(joints), motion.frame_time, motion.values[:, keep])))
    with pytest.raises(ExporterError, match="RightForeArm.*lack rotation channels"):
        corpus_statistics(clip)
