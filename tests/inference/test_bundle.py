"""Bundle verification: a bundle that does not match its manifest is refused, naming what is wrong."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from app.errors import InvalidBundle
from app.inference import GestureModel
from app.inference.bundle import MANIFEST, session_options, sha256_file, verify_bundle


def _edit_manifest(bundle: Path, change) -> None:  # noqa: ANN001 - a small callback
    manifest = json.loads((bundle / MANIFEST).read_text())
    change(manifest)
    (bundle / MANIFEST).write_text(json.dumps(manifest))


def test_load_valid_bundle_reads_manifest(tiny_bundle: Path) -> None:
    model = GestureModel.load(tiny_bundle, threads=2)
    assert (model.name, model.version, model.fps) == ("tiny", "1.0.0", 20)
    assert len(model.joints) == 15
    assert model.template.skeleton.index("LeftHand") > 0
    assert model.text_encoder is not None and model.text_encoder.dim == 8


@pytest.mark.parametrize("name", ["pose_decoder.onnx", "speech_encoder.onnx", "skeleton.bvh"])
def test_verify_bundle_tampered_file_names_it(tiny_bundle: Path, name: str) -> None:
    with (tiny_bundle / name).open("ab") as handle:
        handle.write(b"\0")
    with pytest.raises(InvalidBundle, match=name.replace(".", r"\.")):
        GestureModel.load(tiny_bundle)


def test_verify_bundle_missing_file_names_it(tiny_bundle: Path) -> None:
    (tiny_bundle / "pose_decoder.onnx").unlink()
    with pytest.raises(InvalidBundle, match=r"pose_decoder\.onnx is missing"):
        verify_bundle(tiny_bundle)


def test_verify_bundle_tampered_text_encoder_names_it(tiny_bundle: Path) -> None:
    encoder = tiny_bundle.parent / "text-encoders" / "tiny-text"
    (encoder / "tokenizer.json").write_text((encoder / "tokenizer.json").read_text() + " ")
    with pytest.raises(InvalidBundle, match=r"text encoder file .*tokenizer\.json"):
        verify_bundle(tiny_bundle)


def test_verify_bundle_missing_text_encoder_folder(tiny_bundle: Path) -> None:
    shutil.rmtree(tiny_bundle.parent / "text-encoders")
    with pytest.raises(InvalidBundle, match="tiny-text.*does not exist"):
        verify_bundle(tiny_bundle)


@pytest.mark.parametrize("version", [2, 0, "1", None])
def test_verify_bundle_wrong_schema_version(tiny_bundle: Path, version: object) -> None:
    _edit_manifest(tiny_bundle, lambda m: m.update(schema_version=version))
    with pytest.raises(InvalidBundle, match="schema_version"):
        verify_bundle(tiny_bundle)


@pytest.mark.parametrize("key", ["fps", "normalisation", "files", "joints", "mean_pose", "noise_dim"])
def test_verify_bundle_missing_key_names_it(tiny_bundle: Path, key: str) -> None:
    _edit_manifest(tiny_bundle, lambda m: m.pop(key))
    with pytest.raises(InvalidBundle, match=f"'{key}' is missing"):
        verify_bundle(tiny_bundle)


def test_verify_bundle_missing_nested_key_names_it(tiny_bundle: Path) -> None:
    _edit_manifest(tiny_bundle, lambda m: m["features"].pop("audio_kind"))
    with pytest.raises(InvalidBundle, match=r"features\.'audio_kind'"):
        verify_bundle(tiny_bundle)


def test_verify_bundle_unhashed_file_is_refused(tiny_bundle: Path) -> None:
    _edit_manifest(tiny_bundle, lambda m: m["files"].pop("skeleton.bvh"))
    with pytest.raises(InvalidBundle, match=r"files\.'skeleton\.bvh'"):
        verify_bundle(tiny_bundle)


def test_verify_bundle_wrong_type_is_refused(tiny_bundle: Path) -> None:
    _edit_manifest(tiny_bundle, lambda m: m.update(fps=True))
    with pytest.raises(InvalidBundle, match="'fps' has the wrong type"):
        verify_bundle(tiny_bundle)


@pytest.mark.parametrize("correlation", [1.0, -0.1, "0.9", True, None])
def test_verify_bundle_noise_correlation_outside_0_to_1_is_refused(tiny_bundle: Path, correlation: object) -> None:
    _edit_manifest(tiny_bundle, lambda m: m.update(noise_correlation=correlation))
    with pytest.raises(InvalidBundle, match="noise_correlation must be a number in \\[0, 1\\)"):
        verify_bundle(tiny_bundle)


def test_verify_bundle_broken_json(tiny_bundle: Path) -> None:
    (tiny_bundle / MANIFEST).write_text("{not json")
    with pytest.raises(InvalidBundle, match="not readable JSON"):
        verify_bundle(tiny_bundle)


def test_verify_bundle_no_folder(tmp_path: Path) -> None:
    with pytest.raises(InvalidBundle, match="does not exist"):
        verify_bundle(tmp_path / "nothing")


def test_session_options_fixed_pools() -> None:
    options = session_options(3)
    assert (options.intra_op_num_threads, options.inter_op_num_threads) == (3, 1)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda m: m.__setitem__("fps", 30), "fps is 30"),
        (lambda m: m["features"].__setitem__("sample_rate", 22050), "sample_rate is 22050"),
        (lambda m: m["features"].__setitem__("audio_kind", "spectrogram"), "audio_kind 'spectrogram'"),
        (lambda m: m["features"].__setitem__("audio_dim", 13), "audio_dim is 13"),
    ],
    ids=["fps", "sample-rate", "audio-kind", "audio-dim"],
)
def test_verify_bundle_refuses_features_this_service_does_not_compute(tiny_bundle: Path, change, message: str) -> None:  # noqa: ANN001
    _edit_manifest(tiny_bundle, change)
    with pytest.raises(InvalidBundle, match=message):
        verify_bundle(tiny_bundle)


def test_load_refuses_skeleton_without_a_driven_joint(tiny_bundle: Path) -> None:
    text = (tiny_bundle / "skeleton.bvh").read_text().replace("LeftForeArm", "LeftElbow")
    (tiny_bundle / "skeleton.bvh").write_text(text)
    _edit_manifest(tiny_bundle, lambda m: m["files"].__setitem__("skeleton.bvh", sha256_file(tiny_bundle / "skeleton.bvh")))
    with pytest.raises(InvalidBundle, match="LeftForeArm"):
        GestureModel.load(tiny_bundle)


def test_load_refuses_skeleton_without_a_frame(tiny_bundle: Path) -> None:
    """The first frame gives the channels the model does not drive; without it every BVH and robot reply failed."""
    path = tiny_bundle / "skeleton.bvh"
    head, _ = path.read_text().split("MOTION", 1)
    path.write_text(head + "MOTION\nFrames: 0\nFrame Time: 0.05\n")
    _edit_manifest(tiny_bundle, lambda m: m["files"].__setitem__("skeleton.bvh", sha256_file(path)))
    with pytest.raises(InvalidBundle, match=r"skeleton.bvh: not a usable skeleton template: it has no frame \('Frames: 0'\)"):
        GestureModel.load(tiny_bundle)
