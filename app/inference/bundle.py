"""The model bundle on disk: manifest schema, sha256 verification and ONNX session options.

A bundle is refused as a whole (``InvalidBundle``) when anything in it does not match its
manifest, so that the service never serves a half-copied or edited model.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import onnxruntime as ort

from app.errors import InvalidBundle
from app.speech.acoustic import AUDIO_FEATURES
from app.speech.audio import FPS, HOP, SAMPLE_RATE

SCHEMA_VERSION = 1
MANIFEST = "manifest.json"
SPEECH_ENCODER = "speech_encoder.onnx"
POSE_DECODER = "pose_decoder.onnx"
SKELETON = "skeleton.bvh"
POSE_ROLLOUT = "pose_rollout.onnx"  # the pose decoder's loop over a block of frames (one Scan)
# Files every bundle holds beside its manifest; each must be listed in manifest["files"].
BUNDLE_FILES = (SPEECH_ENCODER, POSE_DECODER, SKELETON)
# Files a bundle may hold (listed and hashed when present): bundles exported before it run frame by frame.
OPTIONAL_FILES = (POSE_ROLLOUT,)
# Files of a text-encoder folder (written by `exporter text-encoder`), hashed in the manifest.
TEXT_ENCODER_FILES = ("model.onnx", "tokenizer.json", "encoder.json")

# Output smoothing longer than this (3 σ = 0.75 s of look-ahead at 20 FPS) would delay live frames noticeably.
MAX_SMOOTHING_SIGMA = 5.0
# Required keys and the JSON type each must have; nested dicts are checked one level down.
REQUIRED: dict[str, type | tuple[type, ...]] = {
    "schema_version": int,
    "name": str,
    "version": str,
    "created": str,
    "fps": int,
    "joints": list,
    "pose_dim": int,
    "window": dict,
    "previous_poses": int,
    "noise_dim": int,
    "speech_dim": int,
    "features": dict,
    "text_encoder": (dict, type(None)),
    "normalisation": dict,
    "mean_pose": list,
    "training": dict,
    "metrics": dict,
    "files": dict,
}
REQUIRED_NESTED: dict[str, tuple[str, ...]] = {
    "window": ("past", "future"),
    "features": ("audio_kind", "audio_dim", "sample_rate", "n_mfcc", "hop", "use_text", "use_audio", "text_dim"),
    "normalisation": ("text", "audio", "motion"),
}


def sha256_file(path: Path) -> str:
    """Hex sha256 of a file, read in chunks so large graphs do not sit in memory twice."""
    digest = hashlib.sha256()
    with path.open("rb") as handle:
        for chunk in iter(lambda: handle.read(1 << 20), b""):
            digest.update(chunk)
    return digest.hexdigest()


def hash_files(folder: Path, names: tuple[str, ...] | list[str]) -> dict[str, str]:
    """``{name: sha256}`` for the named files of a folder (the manifest's ``files`` map)."""
    return {name: sha256_file(folder / name) for name in names}


def read_manifest(folder: Path) -> dict[str, Any]:
    """Parse ``folder/manifest.json`` and check its schema version and required keys."""
    path = folder / MANIFEST
    try:
        manifest = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError as exc:
        raise InvalidBundle(f"Bundle {folder} has no {MANIFEST}; export it with `python -m exporter export`.") from exc
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InvalidBundle(f"{path} is not readable JSON ({exc}); re-export the bundle.") from exc
    if not isinstance(manifest, dict):
        raise InvalidBundle(f"{path} must hold a JSON object; re-export the bundle.")
    check_manifest(manifest, where=str(path))
    return manifest


def write_manifest(folder: Path, manifest: Mapping[str, Any]) -> None:
    """Write ``folder/manifest.json`` the one way every tool writes it (so a re-export diffs only what changed)."""
    (folder / MANIFEST).write_text(json.dumps(manifest, indent=2) + "\n", encoding="utf-8")


def check_manifest(manifest: Mapping[str, Any], *, where: str = MANIFEST) -> None:
    """Raise ``InvalidBundle`` naming the first key that is missing, mistyped or unsupported."""
    version = manifest.get("schema_version")
    if version != SCHEMA_VERSION:
        raise InvalidBundle(
            f"{where}: schema_version {version!r} is not supported (this service reads {SCHEMA_VERSION}); "
            "re-export the bundle with this version of the exporter."
        )
    for key, kind in REQUIRED.items():
        if key not in manifest:
            raise InvalidBundle(f"{where}: required key {key!r} is missing; re-export the bundle.")
        # bool is an int in Python; a JSON true where a count belongs is still wrong.
        value = manifest[key]
        if not isinstance(value, kind) or (kind is int and isinstance(value, bool)):
            raise InvalidBundle(f"{where}: key {key!r} has the wrong type ({type(value).__name__}).")
    for key, subkeys in REQUIRED_NESTED.items():
        for sub in subkeys:
            if sub not in manifest[key]:
                raise InvalidBundle(f"{where}: required key {key}.{sub!r} is missing; re-export the bundle.")
    for name in BUNDLE_FILES:
        if name not in manifest["files"]:
            raise InvalidBundle(f"{where}: files.{name!r} (its sha256) is missing; re-export the bundle.")
    # Optional settings: bundles from before them have white noise (0) and send their poses unsmoothed (0).
    for key, inside, wanted in (
        ("noise_correlation", lambda v: 0.0 <= v < 1.0, "a number in [0, 1)"),
        ("smoothing_sigma", lambda v: 0.0 <= v <= MAX_SMOOTHING_SIGMA,
         f"a number of frames in [0, {MAX_SMOOTHING_SIGMA:g}]"),
    ):
        value = manifest.get(key, 0.0)
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not inside(value):
            raise InvalidBundle(f"{where}: {key} must be {wanted}, not {value!r}.")
    dims = {"joints": len(manifest["joints"]) * 3, "mean_pose": len(manifest["mean_pose"])}
    for key, dim in dims.items():
        if dim != manifest["pose_dim"]:
            raise InvalidBundle(f"{where}: {key} gives {dim} pose values but pose_dim is {manifest['pose_dim']}.")
    check_feature_settings(manifest, where=where)


def check_feature_settings(manifest: Mapping[str, Any], *, where: str = MANIFEST) -> None:
    """The bundle must have been trained on the features this service computes; anything else would be
    served silently misaligned, so it is refused at load time instead of failing request by request."""
    features = manifest["features"]
    expected = {"fps": (manifest["fps"], FPS), "features.sample_rate": (features.get("sample_rate"), SAMPLE_RATE),
                "features.hop": (features.get("hop", HOP), HOP)}
    kind = features.get("audio_kind")
    if kind not in AUDIO_FEATURES:
        raise InvalidBundle(f"{where}: features.audio_kind {kind!r} is not one of {sorted(AUDIO_FEATURES)}.")
    expected["features.audio_dim"] = (features.get("audio_dim"), AUDIO_FEATURES[kind])
    for key, (found, wanted) in expected.items():
        if found != wanted:
            raise InvalidBundle(f"{where}: {key} is {found!r} but this service computes {wanted!r}; "
                                "retrain the model on features built by this version.")


def verify_files(folder: Path, expected: Mapping[str, str], *, what: str = "bundle") -> None:
    """Check every listed file exists and has its recorded sha256; name the first one that does not."""
    for name, digest in expected.items():
        path = folder / name
        if not path.is_file():
            raise InvalidBundle(f"{what} file {path} is missing; copy the whole folder or re-export it.")
        actual = sha256_file(path)
        if actual != digest:
            raise InvalidBundle(
                f"{what} file {path} does not match its manifest (sha256 {actual[:12]}… expected "
                f"{str(digest)[:12]}…); the file was changed or corrupted: copy it again from where it came "
                "from (`git checkout model_store` for the committed store), or export the bundle again."
            )


def text_encoder_folder(folder: Path, manifest: Mapping[str, Any]) -> Path | None:
    """Where the bundle's text encoder lives (a folder shared by bundles), or None when it has none."""
    ref = manifest["text_encoder"]
    if ref is None:
        return None
    for key in ("id", "dim", "path", "files"):
        if key not in ref:
            raise InvalidBundle(f"{folder / MANIFEST}: required key text_encoder.{key!r} is missing.")
    return (folder / ref["path"]).resolve()


def verify_bundle(folder: Path) -> dict[str, Any]:
    """Read and fully verify a bundle (schema, keys, every sha256 incl. the text encoder's); return the manifest."""
    folder = Path(folder)
    if not folder.is_dir():
        raise InvalidBundle(f"Bundle folder {folder} does not exist.")
    manifest = read_manifest(folder)
    verify_files(folder, manifest["files"])
    encoder = text_encoder_folder(folder, manifest)
    if encoder is not None:
        if not encoder.is_dir():
            raise InvalidBundle(
                f"Text encoder folder {encoder} (text_encoder.path of {folder / MANIFEST}) does not exist; "
                "export it with `python -m exporter text-encoder`."
            )
        verify_files(encoder, manifest["text_encoder"]["files"], what="text encoder")
    elif manifest["features"]["use_text"]:
        raise InvalidBundle(f"{folder / MANIFEST}: features.use_text is true but text_encoder is null.")
    return manifest


def session_options(threads: int) -> ort.SessionOptions:
    """ORT options for a serving process: a fixed intra-op pool, no inter-op parallelism, basic graph optimisation.

    Measured on the demo bundle: the extended and layout optimisations make neither graph faster and add
    about 120 ms to opening the speech encoder (start-up).
    """
    options = ort.SessionOptions()
    options.intra_op_num_threads = max(1, int(threads))
    options.inter_op_num_threads = 1
    options.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_BASIC
    return options


def open_session(path: Path, options: ort.SessionOptions) -> ort.InferenceSession:
    """An ONNX Runtime CPU session; a graph ORT cannot load is an invalid bundle, not a crash."""
    try:
        return ort.InferenceSession(str(path), sess_options=options, providers=["CPUExecutionProvider"])
    except Exception as exc:  # onnxruntime raises its own untyped Fail/InvalidGraph errors
        raise InvalidBundle(f"ONNX Runtime cannot load {path}: {exc}") from exc
