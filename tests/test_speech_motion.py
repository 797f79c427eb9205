"""`python -m benchmarks.speech_motion`: how a bundle moves on speech without true motion."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import soundfile as sf

from app.inference import GestureModel
from benchmarks.speech_motion import main, speech_motion
from exporter.synth.speech import SAMPLE_RATE, speak
from tests.fixtures.tiny_bundle import build_tiny_bundle


@pytest.fixture(scope="module")
def clip(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    folder = tmp_path_factory.mktemp("speech")
    spoken = speak(8.0, np.random.default_rng(3), None)
    sf.write(folder / "clip.wav", spoken.samples, SAMPLE_RATE, subtype="PCM_16")
    words = [{"word": w.text, "start": w.start, "end": w.end} for w in spoken.words]
    (folder / "clip.json").write_text(json.dumps(words))
    return folder / "clip.wav", folder / "clip.json"


@pytest.fixture(scope="module")
def model(tmp_path_factory: pytest.TempPathFactory) -> GestureModel:
    return GestureModel.load(build_tiny_bundle(tmp_path_factory.mktemp("store"), "tiny"))


def test_figures_of_a_moving_model(model: GestureModel, clip: tuple[Path, Path]) -> None:
    figures = speech_motion(model, *clip, seeds=2)
    assert figures["speed"] > 0 and figures["acceleration"] > 0 and figures["jerk"] > 0
    assert figures["acceleration_vs_trinity"] == pytest.approx(figures["acceleration"] / 144.7)
    assert figures["frozen_joints"] == [] and figures["slowest_joint"] in model.joints
    assert figures["seeds_apart_cm"] > 0  # the tiny generator uses its noise
    assert figures["seconds"] == pytest.approx(8.0, abs=0.01) and figures["words"] > 5


def test_a_joint_that_never_turns_is_frozen(model: GestureModel, clip: tuple[Path, Path],
                                            monkeypatch: pytest.MonkeyPatch) -> None:
    generate = model.generate_all
    head = model.joints.index("Head")

    def head_held_still(features, seed):  # the model's own motion, but the head's rotation held at frame 0
        poses = generate(features, seed).copy()
        poses[:, 3 * head: 3 * head + 3] = poses[0, 3 * head: 3 * head + 3]
        return poses

    monkeypatch.setattr(model, "generate_all", head_held_still)
    figures = speech_motion(model, *clip, seeds=1)
    assert figures["frozen_joints"] == ["Head"] and figures["slowest_joint"] == "Head"
    assert figures["seeds_apart_cm"] == 0.0  # one seed: nothing to compare


def test_record_stores_the_figures_in_the_manifest(tmp_path: Path, clip: tuple[Path, Path],
                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    bundle = build_tiny_bundle(tmp_path, "tiny")
    manifest = json.loads((bundle / "manifest.json").read_text())
    manifest["metrics"] = {"evaluation": {"samples": 1}}
    (bundle / "manifest.json").write_text(json.dumps(manifest))
    monkeypatch.setattr("sys.argv", ["speech_motion", str(clip[0]), str(clip[1]), "--model", str(bundle),
                                     "--seeds", "2", "--record"])
    main()
    metrics = json.loads((bundle / "manifest.json").read_text())["metrics"]
    assert metrics["evaluation"] == {"samples": 1}  # the held-out evaluation is kept beside it
    real = metrics["real_speech"]
    assert real["audio"] == "clip.wav" and real["transcript"] == "clip.json" and real["seeds"] == 2
    assert real["acceleration_vs_trinity"] == pytest.approx(real["acceleration"] / 144.7)
    GestureModel.load(bundle)  # recording keeps the bundle valid
