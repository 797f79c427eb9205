"""`python -m exporter export RUN --out model_store/NAME`: a trained run → a verified ONNX model bundle.

The generator is exported as two graphs (DESIGN §5): ``speech_encoder.onnx`` (the pose-independent part,
run once per utterance) and ``pose_decoder.onnx`` (FiLM + output layer, run once per frame), with
``pose_rollout.onnx``, the decoder's loop over a block of frames in one call (exporter/rollout.py). The bundle is
written to a temporary folder beside its destination and moved into place only after the parity check:
torch's own rollout (``GestureGenerator.generate``) against the runtime's (``GestureModel``, onnxruntime)
on the same speech, noise and start pose over 600 frames, in denormalised radians. A failed check leaves
nothing behind and exits non-zero.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import shutil
import sys
import tempfile
import warnings
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from app.errors import GestureError
from app.inference.bundle import (
    BUNDLE_FILES,
    MANIFEST,
    MAX_SMOOTHING_SIGMA,
    OPTIONAL_FILES,
    POSE_DECODER,
    POSE_ROLLOUT,
    SCHEMA_VERSION,
    SKELETON,
    SPEECH_ENCODER,
    TEXT_ENCODER_FILES,
    hash_files,
    write_manifest,
)
from app.inference.features import SpeechFeatures
from app.inference.generator import GestureModel, noise_for
from app.inference.smoothing import Smoother
from app.speech.audio import FPS, HOP, SAMPLE_RATE
from exporter.dataset import audio_statistics
from exporter.errors import ExporterError
from exporter.model import SPEECH_DIM, GestureGenerator, ModelConfig
from exporter.rollout import write_pose_rollout
from exporter.staging import replaced_when_done

PARITY_FRAMES = 600  # 30 s at 20 FPS
PARITY_TOLERANCE = 1e-4  # radians, max abs over all frames and features
PARITY_SEED = 1234
OPSET = 17
GRAPH_EDGES = "runtime"  # manifest window.edges of the graphs export_graphs writes (see SpeechEncoderGraph)
N_MFCC = 26


@dataclass
class TrainedRun:
    """What the exporter needs from a training run folder (everything read in :func:`read_run`)."""

    folder: Path
    config: ModelConfig
    state_dict: dict[str, torch.Tensor]
    dataset: dict[str, Any]  # RUN/stats.json: stats, mean pose, joints, fps, text encoder, split sizes
    skeleton: Path
    train_config: dict[str, Any] = field(default_factory=dict)
    summary: dict[str, Any] = field(default_factory=dict)  # epochs run, losses, ... as the run recorded them


def read_run(folder: Path, average: tuple[int, int] | None = None) -> TrainedRun:
    """Read RUN/ as `exporter train` writes it: checkpoints/last.pt, stats.json, skeleton.bvh.

    ``average`` (first, last): the generator's weights are the mean of those epochs' checkpoints
    (checkpoints/epoch_NNN.pt), which calms the epoch-to-epoch swings of adversarial training.

    last.pt holds "generator" (state dict), "model_config", "train_config", "epoch" and "log" (one row per
    epoch); stats.json holds fps, joints, text_encoder, stats, mean_pose, split counts and seconds. This is
    the only place that knows the run folder's layout, so a change in `exporter train` is one edit here.
    """
    folder = Path(folder)
    checkpoint_path = folder / "checkpoints" / "last.pt"
    if not checkpoint_path.is_file():
        raise ExporterError(f"{checkpoint_path} not found: is {folder} a run folder written by `exporter train`?")
    checkpoint = torch.load(checkpoint_path, map_location="cpu", weights_only=False)
    state = _required(checkpoint, "generator", checkpoint_path)
    config = ModelConfig.from_saved(_required(checkpoint, "model_config", checkpoint_path))
    stats_path = folder / "stats.json"
    if not stats_path.is_file():
        raise ExporterError(f"{stats_path} not found (normalisation statistics); re-run `exporter train`.")
    dataset = json.loads(stats_path.read_text(encoding="utf-8"))
    for key in ("stats", "joints", "text_encoder"):
        if key not in dataset:
            raise ExporterError(f"{stats_path} has no {key!r}; re-run `exporter train` with this version.")
    skeleton = folder / "skeleton.bvh"
    if not skeleton.is_file():
        raise ExporterError(f"{skeleton} not found; `exporter train` copies it from the features folder.")
    log = checkpoint.get("log") or []
    summary = {"epochs_trained": checkpoint.get("epoch"), "last_epoch": log[-1] if log else None}
    if average is not None:
        state = averaged_weights(folder / "checkpoints", *average)
        summary["averaged_epochs"] = list(average)
    train_config = dict(checkpoint.get("train_config", {}))
    train_config.pop("model", None)  # already in the manifest's "model"
    return TrainedRun(folder, config, state, dataset, skeleton, _jsonable(train_config), _jsonable(summary))


def averaged_weights(checkpoints: Path, first: int, last: int) -> dict[str, torch.Tensor]:
    """The mean generator state of epochs first..last (each checkpoints/epoch_NNN.pt), in float64, cast back."""
    if not 1 <= first <= last:
        raise ExporterError(f"--average {first}-{last}: give two epochs, the first no later than the last.")
    paths = [checkpoints / f"epoch_{epoch:03d}.pt" for epoch in range(first, last + 1)]
    missing = [p.name for p in paths if not p.is_file()]
    if missing:
        raise ExporterError(f"--average {first}-{last}: {', '.join(missing)} not in {checkpoints} "
                            "(training keeps the last `keep_checkpoints` epochs).")
    states = [_required(torch.load(p, map_location="cpu", weights_only=False), "generator", p) for p in paths]
    if any(state.keys() != states[0].keys() for state in states):
        raise ExporterError(f"--average {first}-{last}: the checkpoints hold different models.")
    return {key: (sum(state[key].double() for state in states) / len(states)).to(states[0][key].dtype)
            for key in states[0]}


def _required(mapping: dict[str, Any], key: str, where: Path) -> Any:
    if key not in mapping:
        raise ExporterError(f"{where} has no {key!r}; was it written by `exporter train`?")
    return mapping[key]


def _jsonable(value: Any) -> Any:
    """Checkpoint values (tensors, numpy scalars) as plain JSON."""
    return json.loads(json.dumps(value, default=lambda v: v.tolist() if hasattr(v, "tolist") else str(v)))


# -- graphs -----------------------------------------------------------------------------------------


class SpeechEncoderGraph(nn.Module):
    """text (1,T+w-1,Dt), audio, noise → speech (1,T,256): GestureGenerator.encode_context.

    The inputs carry each encoded frame's context (past frames before, future - 1 after); the runtime
    supplies it, zeros beyond the utterance's edges, so a block of frames costs only its own windows
    (manifest window.edges = "runtime"). Bundles whose graph pads by itself say "graph" (or nothing).
    """

    def __init__(self, generator: GestureGenerator) -> None:
        super().__init__()
        self.generator = generator

    def forward(self, text: torch.Tensor, audio: torch.Tensor, noise: torch.Tensor) -> torch.Tensor:
        speech = self.generator.encode_context(self.generator.speech_input(text, audio, noise))
        # An ablated stream is unused and the exporter would drop its input; 0·x keeps the contract's inputs.
        c = self.generator.config
        if not c.use_text:
            speech = speech + 0.0 * text[:, c.window - 1 :, :1]
        if not c.use_audio:
            speech = speech + 0.0 * audio[:, c.window - 1 :, :1]
        return speech


class PoseDecoderGraph(nn.Module):
    """speech (B,256), previous (B,k*45) normalised → pose (B,45) normalised: GestureGenerator.decode_pose."""

    def __init__(self, generator: GestureGenerator) -> None:
        super().__init__()
        self.generator = generator

    def forward(self, speech: torch.Tensor, previous: torch.Tensor) -> torch.Tensor:
        # Without FiLM the graph would drop `previous`; adding 0·previous keeps the contract's input.
        pose = self.generator.decode_pose(speech, previous)
        return pose if self.generator.config.use_film else pose + 0.0 * previous[:, :1]


GRAPH_FILES = (*BUNDLE_FILES, *OPTIONAL_FILES)  # what export_graphs and the skeleton make: every file hashed


def export_graphs(generator: GestureGenerator, folder: Path) -> None:
    """Write speech_encoder.onnx (frames dynamic), pose_decoder.onnx (batch dynamic) and its rollout into folder."""
    c = generator.config
    generator.eval()
    frames = c.window + 5  # any length of at least one window works; the frame axis is dynamic
    speech_args = (torch.zeros(1, frames, c.text_dim), torch.zeros(1, frames, c.audio_dim), torch.zeros(1, frames, c.noise_dim))
    pose_args = (torch.zeros(1, SPEECH_DIM), torch.zeros(1, c.previous_poses * c.pose_dim))
    with warnings.catch_warnings(), torch.no_grad():
        # The TorchScript exporter handles the unrolled windowed GRU with a dynamic frame axis quickly and
        # exactly; its deprecation and constant-folding notes are not actionable here.
        warnings.simplefilter("ignore")
        for module, args, path, inputs, output, axes in (
            (SpeechEncoderGraph(generator), speech_args, folder / SPEECH_ENCODER, ["text", "audio", "noise"], "speech", 1),
            (PoseDecoderGraph(generator), pose_args, folder / POSE_DECODER, ["speech", "previous"], "pose", 0),
        ):
            name = "frames" if axes == 1 else "batch"
            out_name = "encoded_frames" if axes == 1 else "batch"  # the encoder gives window - 1 frames fewer
            torch.onnx.export(
                module.eval(), args, str(path), dynamo=False, opset_version=OPSET, input_names=inputs,
                output_names=[output], dynamic_axes={**{n: {axes: name} for n in inputs}, output: {axes: out_name}},
                do_constant_folding=False,  # initializers keep their parameter names; ORT folds at load
            )
    generator.eval()  # the exporter restores the wrapper's mode on the whole tree; make sure dropout is off
    write_pose_rollout(folder / POSE_DECODER, folder / POSE_ROLLOUT)


# -- manifest ---------------------------------------------------------------------------------------


def training_summary(run: TrainedRun) -> dict[str, Any]:
    """Where the model came from: clips and minutes per split, skipped clips, training settings and result."""
    splits = run.dataset.get("splits", {})
    seconds = run.dataset.get("split_seconds", {})
    per_split = {
        split: {
            "clips": count if isinstance(count, int) else len(count),
            "minutes": round(float(seconds.get(split, 0.0)) / 60.0, 2),
        }
        for split, count in splits.items()
    }
    return {
        "run": run.folder.name,
        "text_encoder": run.dataset.get("text_encoder"),
        "splits": per_split,
        "train_config": run.train_config,
        **run.summary,
    }


def build_manifest(
    run: TrainedRun, name: str, version: str, text_encoder: dict[str, Any] | None, files: dict[str, str],
    smoothing: float = 0.0,
) -> dict[str, Any]:
    """The manifest of DESIGN §5 (schema_version 1); metrics start empty for `exporter evaluate` to fill."""
    c, stats = run.config, run.dataset["stats"]
    motion = stats["motion"]
    return {
        "schema_version": SCHEMA_VERSION,
        "name": name,
        "version": version,
        "created": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "fps": int(run.dataset.get("fps", FPS)),
        "joints": list(run.dataset["joints"]),
        "pose_dim": c.pose_dim,
        "window": {"past": c.past, "future": c.future, "edges": GRAPH_EDGES},
        "previous_poses": c.previous_poses,
        "noise_dim": c.noise_dim,
        "noise_correlation": c.noise_correlation,
        "smoothing_sigma": smoothing,
        "speech_dim": SPEECH_DIM,
        "features": {
            "audio_kind": c.audio_kind, "audio_dim": c.audio_dim, "sample_rate": SAMPLE_RATE, "n_mfcc": N_MFCC,
            "hop": HOP, "text_dim": c.text_dim, "use_text": c.use_text, "use_audio": c.use_audio,
        },
        "text_encoder": text_encoder,
        "normalisation": {
            "text": audio_statistics(stats, "text"),  # one stream: its own mean and std
            "audio": audio_statistics(stats, c.audio_kind),
            "motion": {"mean": list(motion["mean"]), "std": list(motion["std"]), "scale": list(motion["scale"])},
        },
        "mean_pose": list(run.dataset.get("mean_pose", motion["mean"])),
        "model": c.to_dict(),
        "training": training_summary(run),
        "metrics": {},
        "files": files,
    }


def text_encoder_reference(out: Path, run: TrainedRun) -> dict[str, Any] | None:
    """``{"id", "dim", "path", "files"}`` of the shared encoder folder STORE/text-encoders/<id>.

    A store that lacks it gets a copy of the encoder the run was trained with (the folder `exporter dataset`
    recorded, checked against its recorded hashes), so a new model needs no separate encoder export.
    """
    if not run.config.use_text:
        return None
    encoder = run.dataset.get("text_encoder") or {}
    encoder_id = encoder.get("id")
    if not encoder_id:
        raise ExporterError("dataset.json names no text_encoder.id; rebuild the features with `exporter dataset`.")
    folder = out.parent / "text-encoders" / encoder_id
    if not all((folder / n).is_file() for n in TEXT_ENCODER_FILES):
        copy_text_encoder(encoder, folder)
    files = hash_files(folder, TEXT_ENCODER_FILES)
    if encoder.get("files") and encoder["files"] != files:
        raise ExporterError(f"text encoder {folder} differs from the one the run was trained with "
                            f"({encoder.get('folder')}); use that encoder or rebuild the features.")
    dim = int(json.loads((folder / "encoder.json").read_text(encoding="utf-8"))["dim"])
    if dim != run.config.text_dim:
        raise ExporterError(f"text encoder {folder} is {dim}-dim but the model was trained on {run.config.text_dim}.")
    return {"id": encoder_id, "dim": dim, "path": f"../text-encoders/{encoder_id}", "files": files}


def copy_text_encoder(recorded: dict[str, Any], folder: Path) -> None:
    """Copy the run's text encoder (dataset.json's text_encoder.folder) into a store, atomically."""
    source = Path(recorded["folder"]) if recorded.get("folder") else None
    if source is None or not all((source / n).is_file() for n in TEXT_ENCODER_FILES):
        raise ExporterError(
            f"text encoder {folder} is missing and the folder the features were built with "
            f"({source or 'not recorded'}) is not there; export it with "
            f"`python -m exporter text-encoder --out {folder}`.")
    if recorded.get("files") and hash_files(source, TEXT_ENCODER_FILES) != recorded["files"]:
        raise ExporterError(f"text encoder {source} changed since the features were built; rebuild the features.")
    folder.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{folder.name}.", suffix=".partial", dir=folder.parent))
    try:
        for name in TEXT_ENCODER_FILES:
            shutil.copyfile(source / name, staging / name)
        staging.chmod(0o755)
        staging.rename(folder)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    print(f"copied text encoder {source} → {folder}")


# -- parity -----------------------------------------------------------------------------------------


def parity_inputs(config: ModelConfig, frames: int, seed: int) -> SpeechFeatures:
    """Normalised speech-like inputs (unit normal, as normalised features are) shared by both sides."""
    rng = np.random.default_rng(seed)
    text = rng.standard_normal((frames, config.text_dim), dtype=np.float32)
    audio = rng.standard_normal((frames, config.audio_dim), dtype=np.float32)
    return SpeechFeatures(text, audio, frames / FPS)


def torch_rollout(generator: GestureGenerator, speech: SpeechFeatures, seed: int, scale: np.ndarray, mean: np.ndarray) -> np.ndarray:
    """Reference: GestureGenerator.generate from the mean pose, denormalised: (frames, 45) float64 radians."""
    noise = noise_for(seed, speech.frames, generator.config.noise_dim, generator.config.noise_correlation)
    with torch.no_grad():
        poses = generator.eval().generate(
            torch.from_numpy(speech.text)[None], torch.from_numpy(speech.audio)[None], torch.from_numpy(noise)[None]
        )[0].numpy()
    return poses.astype(np.float64) * scale + mean


def check_parity(generator: GestureGenerator, bundle: Path, frames: int = PARITY_FRAMES, seed: int = PARITY_SEED) -> float:
    """Max abs difference (radians) between torch's and the runtime's rollout of the bundle in `bundle`."""
    model = GestureModel.load(bundle, threads=1)
    speech = parity_inputs(generator.config, frames, seed)
    expected = torch_rollout(generator, speech, seed, model._scale, model._mean)
    smoother = Smoother(model.smoothing, model.pose_dim)  # what the runtime sends is smoothed; the network is not
    expected = np.concatenate([smoother.push(expected), smoother.finish()])
    actual = model.generate_all(speech, seed)
    return float(np.max(np.abs(actual - expected)))


# -- command ----------------------------------------------------------------------------------------


_LABEL = re.compile(r"(?!\.)[\w.+-]{1,100}")


def check_replaceable(out: Path) -> None:
    """--force replaces a bundle (a folder with a manifest) or an empty folder, never a model store, its shared
    text encoders or any other folder, whose files it would delete."""
    if not out.is_dir():
        raise ExporterError(f"--out {out} is a file, not a bundle folder; choose another --out.")
    if (out / MANIFEST).is_file() or not any(out.iterdir()):
        return
    what = ("a model store (it holds bundles)" if any((child / MANIFEST).is_file() for child in out.iterdir())
            else "the store's shared text encoders" if out.name == "text-encoders" else "a folder that is no bundle")
    raise ExporterError(f"--out {out} is {what}; --force replaces only a bundle: give the bundle's own folder, "
                        f"such as {out / 'mybundle'}.")


def export_bundle(run_folder: Path, out: Path, *, name: str | None = None, version: str = "1.0.0", force: bool = False,
                  smoothing: float = 0.0, average: tuple[int, int] | None = None) -> float:
    """Export RUN to the bundle `out`; returns the parity figure. Raises ExporterError on any failure (nothing written).

    ``smoothing``: σ in frames of the Gaussian the runtime applies to the poses it sends (0: none).
    ``average``: (first, last) epochs whose weights are averaged (see read_run); None: the last checkpoint.
    """
    out = Path(out)
    if out.exists() and not force:
        raise ExporterError(f"{out} exists; pass --force to replace it or choose another --out.")
    if out.exists():
        check_replaceable(out)
    for what, value in (("--name", name if name is not None else out.name), ("--version", version)):
        if not _LABEL.fullmatch(value):  # it comes back in headers and in GET /v1/models
            raise ExporterError(f"{what} {value!r} is not a name the service can report: use 1 to 100 letters, "
                                "digits and . _ + - (not starting with a dot), like mymodel or 1.2.0")
    if not math.isfinite(smoothing) or not 0 <= smoothing <= MAX_SMOOTHING_SIGMA:
        raise ExporterError(f"--smoothing-sigma {smoothing:g} is not a σ in frames from 0 to {MAX_SMOOTHING_SIGMA:g}; "
                            "0 sends the poses as the model makes them.")
    run = read_run(run_folder, average)
    generator = GestureGenerator(run.config)
    generator.load_state_dict(run.state_dict)
    generator.eval()
    text_encoder = text_encoder_reference(out, run)
    with replaced_when_done(out) as staging:
        export_graphs(generator, staging)
        shutil.copyfile(run.skeleton, staging / SKELETON)
        manifest = build_manifest(run, name or out.name, version, text_encoder, hash_files(staging, GRAPH_FILES),
                                  smoothing)
        write_manifest(staging, manifest)
        parity = check_parity(generator, staging)
        print(f"parity: max |torch - onnxruntime| = {parity:.3e} rad over {PARITY_FRAMES} frames (tolerance {PARITY_TOLERANCE:g})")
        if not parity <= PARITY_TOLERANCE:  # also catches NaN
            raise ExporterError(f"parity check failed: {parity:.3e} rad > {PARITY_TOLERANCE:g}; no bundle written.")
        manifest["parity"] = {"max_abs_rad": parity, "frames": PARITY_FRAMES, "tolerance": PARITY_TOLERANCE}
        write_manifest(staging, manifest)
    return parity


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("run", type=Path, help="training run folder (written by `exporter train`)")
    parser.add_argument("--out", type=Path, required=True, help="bundle folder to write, e.g. model_store/default")
    parser.add_argument("--name", help="model name in the manifest (default: the --out folder's name)")
    parser.add_argument("--version", default="1.0.0", help="model version in the manifest")
    parser.add_argument("--force", action="store_true", help="replace an existing bundle at --out")
    parser.add_argument("--smoothing-sigma", type=float, default=0.0,
                        help="σ in frames of a Gaussian over the poses the service sends (default 0: none)")
    parser.add_argument("--average", type=epoch_range, metavar="FIRST-LAST",
                        help="export the mean of these epochs' weights (e.g. 18-22) instead of the last checkpoint")


def epoch_range(text: str) -> tuple[int, int]:
    first, _, last = text.partition("-")
    try:
        return int(first), int(last or first)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not FIRST-LAST, e.g. 18-22") from None


def run(args: argparse.Namespace) -> int:
    try:
        export_bundle(args.run, args.out, name=args.name, version=args.version, force=args.force,
                      smoothing=args.smoothing_sigma, average=args.average)
    except (ExporterError, GestureError) as exc:  # a bundle the runtime refuses is a failed export, not a crash
        print(f"export failed: {exc}", file=sys.stderr)
        return 1
    print(f"wrote {args.out}")
    return 0
