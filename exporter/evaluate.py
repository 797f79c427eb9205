"""`python -m exporter evaluate --model BUNDLE DATA`: the paper's objective table for one or more bundles.

DATA is a features folder written by `exporter dataset` (its test split is used) or a GENEA-layout folder
(every clip is used, features computed by the bundle itself). Clips are cut into segments of equal length;
up to ``--samples`` of them are evaluated, each generated from the mean pose with its own seed. Metrics are
on 3D positions of the 15 driven joints in cm: acceleration, jerk, RMSE against the ground truth, and the
Fréchet Gesture Distance (exporter.fgd; its autoencoder learns from the training split, or from every clip
of a GENEA-layout folder).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from app.errors import GestureError
from app.inference.bundle import read_manifest, write_manifest
from app.inference.features import SpeechFeatures
from app.inference.generator import GestureModel
from app.motion.bvh import read_bvh
from app.motion.features import motion_features
from app.motion.kinematics import feature_positions
from app.speech.audio import decode_wav
from app.speech.transcripts import parse_transcript
from exporter.arguments import at_least_one, positive
from exporter.dataset import audio_stream, find_clips
from exporter.errors import ExporterError
from exporter.metrics import acceleration, hands_apart, jerk, rmse, speed, summarise

Clip = tuple[str, list[SpeechFeatures], np.ndarray]  # name, speech features per model, true motion (frames, 45)


def features_folder_clips(folder: Path, models: list[GestureModel]) -> Iterator[Clip]:
    """Test-split clips of a features folder, normalised for each model."""
    document = json.loads((folder / "dataset.json").read_text())
    for model in models:
        if not model.manifest["features"]["use_text"]:
            continue  # a no-text model ignores the stored word vectors
        encoder = model.manifest["text_encoder"]["id"]
        if document["text_encoder"]["id"] != encoder:
            raise ExporterError(
                f"{folder} was built with text encoder {document['text_encoder']['id']!r}, "
                f"{model.name} uses {encoder!r}"
            )
    stems = document["splits"].get("test") or []
    if not stems:
        # Falling back to other splits would report training-set numbers as if they were test numbers.
        raise ExporterError(f"{folder} has no test split; rebuild it with more clips or evaluate a GENEA-layout folder")
    for stem in stems:
        with np.load(folder / "clips" / f"{stem}.npz") as clip:
            streams = dict(clip)
        duration = len(streams["motion"]) / models[0].fps
        speech = [
            m.features_from_frames(streams["text"], audio_stream(streams, m.manifest["features"]["audio_kind"]), duration)
            for m in models
        ]
        yield stem, speech, streams["motion"].astype(np.float64)


def genea_folder_clips(folder: Path, models: list[GestureModel]) -> Iterator[Clip]:
    """Every clip of a GENEA-layout folder, with speech features computed by each bundle itself."""
    clips, _, _ = find_clips(folder)
    for clip in clips:
        try:
            audio = decode_wav(clip.audio)
            words = clip.transcript.read_bytes() if clip.transcript else None
            transcript = parse_transcript(words, duration=audio.duration) if words is not None else None
            speech = [m.speech_features(audio, transcript) for m in models]
            motion = motion_features(read_bvh(clip.motion))
        except GestureError as exc:  # one unusable clip is reported and skipped, as `exporter dataset` does
            print(f"{clip.stem}: skipped: {exc}", file=sys.stderr)
            continue
        n = min(min(s.frames for s in speech), len(motion))
        yield clip.stem, [s.cut(0, n) for s in speech], motion[:n]


def segments(clips: Iterator[Clip], frames: int, samples: int, seed: int) -> list[Clip]:
    """Non-overlapping segments of ``frames`` frames; a seeded choice of ``samples`` of them if there are more."""
    found = []
    for stem, speech, motion in clips:
        for start in range(0, len(motion) - frames + 1, frames):
            cut = [s.cut(start, start + frames) for s in speech]
            found.append((f"{stem}@{start}", cut, motion[start : start + frames]))
    if len(found) > samples:
        chosen = np.random.default_rng(seed).choice(len(found), size=samples, replace=False)
        found = [found[i] for i in sorted(chosen)]
    return found


def training_positions(data: Path, template: Any) -> list[np.ndarray]:
    """Positions of the motion FGD's autoencoder learns from: the training split, else every clip."""
    if (data / "dataset.json").is_file():
        document = json.loads((data / "dataset.json").read_text())
        out = []
        for stem in document["splits"].get("train") or []:
            with np.load(data / "clips" / f"{stem}.npz") as clip:
                out.append(feature_positions(clip["motion"].astype(np.float64), template))
        return out
    clips, _, _ = find_clips(data)
    return [feature_positions(motion_features(read_bvh(c.motion)), template) for c in clips]


def evaluate(models: list[GestureModel], data: Path, samples: int, segment_seconds: float, seed: int,
             fgd_epochs: int = 30) -> dict:
    """The table as a dict: ground_truth, model, mean_pose, then any further bundles by name.

    Model rows also get ``seeds_apart``: how far apart (cm, the farther hand, mean over frames) two seeds'
    motions for the same speech are. ``fgd_epochs`` = 0 leaves FGD out.
    """
    reference = models[0]
    source = features_folder_clips if (data / "dataset.json").is_file() else genea_folder_clips
    frames = int(round(segment_seconds * reference.fps))
    chosen = segments(source(data, models), frames, samples, seed)
    if not chosen:
        raise ExporterError(f"{data} has no clip of at least {segment_seconds} s to evaluate")
    template, fps = reference.template, reference.fps
    mean_pose = np.asarray(reference.manifest["mean_pose"], dtype=np.float64)
    rows: dict[str, dict[str, list[float]]] = {}
    series: dict[str, list[np.ndarray]] = {}  # positions per row, for FGD

    def add(row: str, positions: np.ndarray, truth: np.ndarray) -> None:
        series.setdefault(row, []).append(positions)
        values = rows.setdefault(row, {"speed": [], "acceleration": [], "jerk": [], "rmse": []})
        values["speed"].append(speed(positions, fps))
        values["acceleration"].append(acceleration(positions, fps))
        values["jerk"].append(jerk(positions, fps))
        values["rmse"].append(rmse(positions, truth))

    for i, (_, speech, motion) in enumerate(chosen):
        truth = feature_positions(motion, template)
        add("ground_truth", truth, truth)
        for k, (model, model_speech) in enumerate(zip(models, speech)):
            row = "model" if k == 0 else model.name
            positions = feature_positions(model.generate_all(model_speech, seed + i), template)
            add(row, positions, truth)
            # Another seed for the same speech: how far apart two draws are (0 for a model that ignores its noise).
            other = feature_positions(model.generate_all(model_speech, seed + len(chosen) + i), template)
            rows[row].setdefault("seeds_apart", []).append(hands_apart(positions, other, model.joints))
        add("mean_pose", feature_positions(np.tile(mean_pose, (len(motion), 1)), template), truth)
    table: dict = {row: {metric: summarise(v) for metric, v in values.items()} for row, values in rows.items()}
    if fgd_epochs > 0:
        from exporter.fgd import GestureEmbedding, windows

        embedding = GestureEmbedding.train(np.concatenate([windows(p) for p in training_positions(data, template)]),
                                           epochs=fgd_epochs, seed=seed)
        for row in table:
            table[row]["fgd"] = embedding.distance(series[row], series["ground_truth"])
    table["samples"], table["samples_asked"] = len(chosen), samples
    table["segment_seconds"] = segment_seconds
    return table


def format_table(table: dict) -> str:
    """The paper's layout: one row per model, mean ± std of each metric."""
    lines = [f"{'':<16}{'Speed (cm/s)':>18}{'Acc. (cm/s²)':>20}{'Jerk (cm/s³)':>22}{'RMSE (cm)':>18}{'FGD':>10}"
             f"{'Seeds: hands apart (cm)':>26}"]
    for row, values in table.items():
        if not isinstance(values, dict):
            continue
        cells = [f"{values[m]['mean']:.2f} ± {values[m]['std']:.2f}" if m in values else "-"
                 for m in ("speed", "acceleration", "jerk", "rmse", "seeds_apart")]
        fgd = f"{values['fgd']:.2f}" if "fgd" in values else "-"
        lines.append(f"{row:<16}{cells[0]:>18}{cells[1]:>20}{cells[2]:>22}{cells[3]:>18}{fgd:>10}{cells[4]:>26}")
    lines.append(f"({table['samples']} samples of {table['segment_seconds']:g} s)")
    if table.get("samples_asked", table["samples"]) > table["samples"]:
        lines.append(f"(--samples {table['samples_asked']} asked for more: the data holds only {table['samples']} "
                     "segments of that length)")
    return "\n".join(lines)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("data", type=Path, help="features folder (its test split) or GENEA-layout folder")
    parser.add_argument("--model", type=Path, action="append", required=True,
                        help="bundle folder; repeat to compare several bundles (the first is the 'model' row)")
    parser.add_argument("--samples", type=at_least_one, default=50, help="number of segments to evaluate (default 50)")
    parser.add_argument("--segment-seconds", type=positive, default=10.0, help="length of a segment (default 10 s)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the segment choice and the noise")
    parser.add_argument("--fgd-epochs", type=int, default=30,
                        help="training epochs of FGD's motion autoencoder (0: no FGD)")
    parser.add_argument("--json", type=Path, help="also write the table as JSON here")
    parser.add_argument("--record", action="store_true",
                        help="store the table in the first bundle's manifest.json under 'metrics'")


def run(args: argparse.Namespace) -> int:
    models = [GestureModel.load(path) for path in args.model]
    table = evaluate(models, args.data, args.samples, args.segment_seconds, args.seed, args.fgd_epochs)
    print(format_table(table))
    if args.json:
        args.json.write_text(json.dumps(table, indent=1))
    if args.record:
        record_metrics(args.model[0], {"evaluation": table, "data": str(args.data)})
    return 0


def record_metrics(bundle: Path, entries: dict[str, Any]) -> None:
    """Store ``entries`` under the bundle's manifest ``metrics``, keeping the others there. manifest.json is
    not among the hashed files, so recording keeps the bundle valid."""
    manifest = read_manifest(bundle)
    manifest["metrics"] = manifest.get("metrics", {}) | entries
    write_manifest(bundle, manifest)
