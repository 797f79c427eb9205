"""`python -m exporter dataset DIR --out FEATURES`: aligned 20 FPS training features from a GENEA-layout folder.

Every step calls the service's own code (audio decoding, acoustic frames, transcript parsing, the ONNX text
encoder, BVH reading, exponential maps), so the model trains on exactly what it will be served.

Output layout (read by `exporter.train` and `exporter.evaluate`):
    FEATURES/dataset.json      fps, encoder, splits, normalisation statistics, mean pose, clips, skipped
    FEATURES/skeleton.bvh      the corpus skeleton with one frame of mean channel values (the bundle template)
    FEATURES/clips/<stem>.npz  float32 text (T, D), mfcc (T, 26), mel (T, 64), prosody (T, 2), motion (T, 45)
"""

from __future__ import annotations

import argparse
import json
import random
import re
import sys
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from app.errors import GestureError
from app.inference.bundle import TEXT_ENCODER_FILES, hash_files
from app.motion.bvh import Motion, Skeleton, read_bvh, write_bvh
from app.motion.units import converted_note, in_centimetres
from app.motion.features import motion_features, skeleton_template
from app.motion.joints import UPPER_BODY_JOINTS, driven_joints
from app.speech.acoustic import all_audio_frames
from app.speech.audio import FPS, decode_wav, frame_count
from app.speech.text import TextEncoder, text_frames
from app.speech.transcripts import Word, parse_transcript
from exporter.errors import ExporterError
from exporter.staging import replaced_when_done

DEFAULT_TEXT_ENCODER = Path("model_store/text-encoders/all-minilm-l6-v2")
# Paper, Section III.F: 84 % train (205 min), 7.4 % validation (18 min), 8.6 % test (21 min), by duration.
SPLIT_FRACTIONS = {"train": 0.84, "validation": 0.074, "test": 0.086}
MAX_LENGTH_MISMATCH_S = 1.0
STREAMS = ("text", "mfcc", "mel", "prosody", "motion")
TRANSCRIPT_SUFFIXES = (".json", ".tsv", ".textgrid", ".txt", ".srt", ".vtt", ".ctm", ".csv")  # compared in lower case


@dataclass(frozen=True)
class ClipFiles:
    stem: str
    audio: Path
    motion: Path
    transcript: Path | None


def _listed(folder: Path) -> list[Path]:
    """The folder's files, sorted, without hidden ones: a corpus zipped on a Mac has a "._clip.bvh" of
    Finder metadata beside every clip."""
    return sorted(p for p in folder.iterdir() if p.is_file() and not p.name.startswith("."))


def find_clips(root: Path) -> tuple[list[ClipFiles], list[dict[str, str]], list[dict[str, str]]]:
    """Match Audio/, Motion/ and Transcripts/ files by stem (GENEA 2020 / Trinity layout).

    The GENEA 2022/23 layout (wav/, bvh/, tsv/) is accepted too. Clips missing audio or motion are
    skipped, not guessed at; a clip without a transcript is kept with a note (its text is the silence vector).
    Returns (clips, skipped, notes).
    """
    layouts = [("Audio", "Motion", "Transcripts"), ("wav", "bvh", "tsv")]
    for audio_dir, motion_dir, text_dir in layouts:
        if (root / audio_dir).is_dir() and (root / motion_dir).is_dir():
            break
    else:
        raise ExporterError(f"{root} has no Audio/ and Motion/ folders (nor wav/ and bvh/): not a GENEA-layout folder")
    audio = {p.stem: p for p in _listed(root / audio_dir) if p.suffix.lower() == ".wav"}
    motion = {p.stem: p for p in _listed(root / motion_dir) if p.suffix.lower() == ".bvh"}
    texts: dict[str, Path] = {}
    notes: list[dict[str, str]] = []
    if (root / text_dir).is_dir():
        for p in _listed(root / text_dir):
            if p.suffix.lower() in TRANSCRIPT_SUFFIXES:  # take1.JSON as take1.json, as .WAV and .BVH are
                if p.stem in texts:
                    notes.append({"stem": p.stem, "note": f"two transcripts: {texts[p.stem].name} was read, "
                                                          f"{p.name} was not"})
                texts.setdefault(p.stem, p)
    clips, skipped = [], []
    for stem in sorted(audio.keys() | motion.keys()):
        if stem not in audio or stem not in motion:
            missing = "audio" if stem not in audio else "motion"
            other = (audio if missing == "audio" else motion).keys()  # where its file would be
            twin = next((s for s in other if s != stem and s.casefold() == stem.casefold()), None)
            hint = f" ({twin!r} differs only in case: names are matched exactly)" if twin else ""
            skipped.append({"stem": stem, "reason": f"no {missing} file{hint}"})
            continue
        if stem not in texts:
            notes.append({"stem": stem, "note": "no transcript: its text features are the silence vector"})
        clips.append(ClipFiles(stem, audio[stem], motion[stem], texts.get(stem)))
    for stem in sorted(texts.keys() - audio.keys() - motion.keys()):  # a transcript named for no take: a typo?
        skipped.append({"stem": stem, "reason": f"only a transcript ({texts[stem].name}): no audio or motion file "
                                                "of this name"})
    return clips, skipped, notes


def training_words(path: Path, duration: float) -> tuple[tuple[Word, ...], str | None]:
    """A take's words, checked as uploads are except against its audio's end: aligners put a last word at or
    past the end of a recording (the GENEA 2020 transcripts have one at exactly 20.000 s), and such a word has no
    frame to condition; it is left out with a note instead of the take being lost."""
    transcript = parse_transcript(path.read_bytes())
    inside = tuple(Word(w.word, w.start, min(w.end, duration)) for w in transcript.words if w.start < duration)
    left_out = len(transcript.words) - len(inside)
    return inside, (f"{left_out} word(s) at or after the end of its audio ({duration:.2f} s) were left out"
                    if left_out else None)


def clip_features(clip: ClipFiles, encoder: TextEncoder) -> tuple[dict[str, np.ndarray], Motion, float, str | None]:
    """All streams of one clip at 20 FPS, cut to a common length, its motion in centimetres, and a note when
    the file was in another unit or words past the end of its audio were left out; raises ValueError when
    lengths disagree."""
    audio = decode_wav(clip.audio)
    read = read_bvh(clip.motion)
    motion, unit = in_centimetres(read)
    note = None if unit == "cm" else converted_note(unit, read)
    driven_joints(motion.skeleton, UPPER_BODY_JOINTS)  # a bundle must be able to write every joint it drives
    motion_duration = motion.values.shape[0] * motion.frame_time
    mismatch = abs(audio.duration - motion_duration)
    if mismatch > MAX_LENGTH_MISMATCH_S:
        raise ValueError(
            f"audio is {audio.duration:.2f} s but motion is {motion_duration:.2f} s "
            f"({mismatch:.2f} s apart, more than {MAX_LENGTH_MISMATCH_S:.0f} s)"
        )
    n_audio = frame_count(audio.duration)
    words, word_note = training_words(clip.transcript, audio.duration) if clip.transcript else ((), None)
    if word_note is not None:
        note = word_note if note is None else f"{note}; {word_note}"
    streams = {
        "text": text_frames(words, n_audio, encoder),
        **all_audio_frames(audio),  # mfcc, mel, prosody from one spectrum
        "motion": motion_features(motion, UPPER_BODY_JOINTS, FPS),
    }
    n = min(len(a) for a in streams.values())
    return {k: np.ascontiguousarray(v[:n], dtype=np.float32) for k, v in streams.items()}, motion, n / FPS, note


def split_by_duration(durations: dict[str, float], seed: int) -> dict[str, list[str]]:
    """Assign whole files to splits so each split's share of the total duration is near the paper's.

    Test and validation are filled first from a seeded shuffle; with three or more files each split
    gets at least one, so a small corpus still has something to validate and test on.
    """
    stems = sorted(durations)
    random.Random(seed).shuffle(stems)
    total = sum(durations.values())
    splits: dict[str, list[str]] = {"train": [], "validation": [], "test": []}
    for name in ("test", "validation"):
        goal = SPLIT_FRACTIONS[name] * total
        taken = 0.0
        while stems and len(stems) > 1 and (taken < goal or (not splits[name] and len(durations) >= 3)):
            # Stop before overshooting by more than half a file when the goal is nearly met.
            if splits[name] and taken + durations[stems[0]] / 2 > goal:
                break
            stem = stems.pop(0)
            splits[name].append(stem)
            taken += durations[stem]
    splits["train"] = stems
    return {k: sorted(v) for k, v in splits.items()}


def stream_statistics(clips: dict[str, dict[str, np.ndarray]], stems: list[str]) -> dict[str, dict[str, list[float]]]:
    """Per-dimension mean and std over the training split; motion also gets the scale for the tanh output."""
    stats: dict[str, dict[str, list[float]]] = {}
    for stream in STREAMS:
        data = np.concatenate([clips[s][stream] for s in stems]).astype(np.float64)
        mean = data.mean(axis=0)
        std = np.maximum(data.std(axis=0), 1e-6)
        stats[stream] = {"mean": mean.tolist(), "std": std.tolist()}
        if stream == "motion":
            # The generator ends in tanh: normalised poses must lie inside (-1, 1) with some headroom.
            scale = np.maximum(np.abs(data - mean).max(axis=0) * 1.1, 1e-3)
            stats[stream]["scale"] = scale.tolist()
    return stats


def build_dataset(root: Path, out: Path, encoder_dir: Path, seed: int = 0, progress: bool = True) -> dict:
    """Build FEATURES from a GENEA-layout folder; returns the dataset.json document.

    Written beside ``out`` and put in its place only when whole: a build that fails or is interrupted leaves an
    earlier features folder as it was, never its dataset.json beside another corpus's clips.
    """
    out = Path(out)
    if out.exists() and not (out.is_dir() and ((out / "dataset.json").is_file() or not any(out.iterdir()))):
        raise ExporterError(f"--out {out} exists and is no features folder (it has no dataset.json); give a new "
                            "folder, or an earlier features folder to rebuild")
    encoder = TextEncoder.load(encoder_dir)
    with replaced_when_done(out) as staging:
        return _build(root, staging, encoder, encoder_dir, seed, progress)


def _build(root: Path, out: Path, encoder: TextEncoder, encoder_dir: Path, seed: int, progress: bool) -> dict:
    """build_dataset's work, into the folder ``out`` (a staging folder)."""
    files, skipped, notes = find_clips(root)
    (out / "clips").mkdir(parents=True, exist_ok=True)
    features: dict[str, dict[str, np.ndarray]] = {}
    durations: dict[str, float] = {}
    motions: list[Motion] = []  # a sample of the frames of each clip on the first clip's skeleton, for the template
    template_source = ""
    for i, clip in enumerate(files, 1):
        try:
            streams, motion, duration, unit_note = clip_features(clip, encoder)
        except (ValueError, GestureError) as exc:
            skipped.append({"stem": clip.stem, "reason": str(exc)})
            print(f"[{i}/{len(files)}] {clip.stem}: skipped: {exc}", file=sys.stderr)
            continue
        if unit_note is not None:
            notes.append({"stem": clip.stem, "note": unit_note})
            print(f"[{i}/{len(files)}] {clip.stem}: {unit_note}", file=sys.stderr)
        np.savez(out / "clips" / f"{clip.stem}.npz", **streams)
        features[clip.stem] = streams
        durations[clip.stem] = duration
        # The template needs channel means only: a sixth of the frames is plenty and keeps hours of data small
        # (a copy, so the clip's full-rate values are freed). The features use the driven joints' rotations only,
        # so a clip on another skeleton (more joints, another rotation order) still trains; it is noted.
        if not motions or motions[0].skeleton.same_layout(motion.skeleton):
            motions.append(Motion(motion.skeleton, motion.frame_time * 6, motion.values[::6].copy()))
            template_source = template_source or clip.stem
        else:
            notes.append({"stem": clip.stem, "note": f"its skeleton differs from {template_source}'s ("
                          f"{skeleton_difference(motions[0].skeleton, motion.skeleton)}); its motion is used, "
                          f"the bundle's skeleton template comes from the clips shaped like {template_source}"})
        if progress:
            print(f"[{i}/{len(files)}] {clip.stem}: {duration:.1f} s, {len(streams['motion'])} frames", file=sys.stderr)
    if not features:
        if not skipped:
            raise ExporterError(f"no clips in {root}: its Audio/ and Motion/ folders hold no .wav and .bvh files "
                                "of the same name (Audio/take1.wav with Motion/take1.bvh)")
        raise ExporterError(f"no usable clips in {root}: {grouped_reasons(skipped)}")
    notes = [n for n in notes if n["stem"] in features]  # a skipped clip has its reason, not notes besides
    splits = split_by_duration(durations, seed)
    stats = stream_statistics(features, splits["train"] or sorted(features))
    try:
        (out / "skeleton.bvh").write_text(write_bvh(skeleton_template(motions)), encoding="utf-8")
    except GestureError as exc:
        raise ExporterError(f"the skeleton of {template_source} cannot be the bundle's template: {exc}") from exc
    document = {
        "fps": FPS,
        "source": str(root),
        # Where the encoder came from and what it was, so `exporter export` can copy it into a new store.
        "text_encoder": {"id": encoder.id, "dim": encoder.dim, "folder": str(Path(encoder_dir).resolve()),
                         "files": hash_files(Path(encoder_dir), TEXT_ENCODER_FILES)},
        "streams": {k: int(next(iter(features.values()))[k].shape[1]) for k in STREAMS},
        "joints": list(UPPER_BODY_JOINTS),
        "splits": splits,
        "split_seconds": {k: round(sum(durations[s] for s in v), 2) for k, v in splits.items()},
        "stats": stats,
        "mean_pose": stats["motion"]["mean"],
        "clips": {
            s: {"frames": int(len(features[s]["motion"])), "duration": round(durations[s], 3),
                "split": next(k for k, v in splits.items() if s in v)}
            for s in sorted(features)
        },
        "skipped": skipped,
        "notes": notes,
    }
    (out / "dataset.json").write_text(json.dumps(document, indent=1), encoding="utf-8")
    return document


def skeleton_difference(a: Skeleton, b: Skeleton) -> str:
    """What first differs between two skeletons, in words."""
    extra, missing = [n for n in b.names if n not in a.names], [n for n in a.names if n not in b.names]
    if extra or missing:
        return "; ".join(f"{what} {', '.join(names[:5])}" for what, names in (("adds", extra), ("lacks", missing)) if names)
    for joint in a.joints:
        other = b.joints[b.index(joint.name)]
        if joint.channels != other.channels:
            return f"joint {joint.name} has channels {' '.join(other.channels) or 'none'}, not {' '.join(joint.channels) or 'none'}"
        parents = [s.joints[j.parent].name if j.parent >= 0 else None for s, j in ((a, joint), (b, other))]
        if parents[0] != parents[1]:
            return f"joint {joint.name} hangs from {parents[1] or 'nothing'}, not {parents[0] or 'nothing'}"
    return "its joints are in another order"


def grouped_reasons(skipped: list[dict[str, str]]) -> str:
    """Skip reasons with the clips they apply to, each reason once (a whole corpus often fails for one reason)."""
    by_reason: dict[str, list[str]] = {}
    for item in skipped:
        # The clip's file names in a reason ("Motion/a.bvh: line 3") would keep equal reasons apart.
        reason = re.sub(rf"(?<![\w.-]){re.escape(item['stem'])}(?=\.\w+)", "<clip>", item["reason"])
        by_reason.setdefault(reason, []).append(item["stem"])
    return "; ".join(f"{', '.join(stems[:3])}{f' and {len(stems) - 3} more' if len(stems) > 3 else ''}: {reason}"
                     for reason, stems in by_reason.items())


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("source", type=Path, help="GENEA-layout folder: Audio/*.wav, Motion/*.bvh, Transcripts/*")
    parser.add_argument("--out", type=Path, required=True, help="features folder to write")
    parser.add_argument("--text-encoder", type=Path, default=DEFAULT_TEXT_ENCODER,
                        help=f"exported text encoder folder (default {DEFAULT_TEXT_ENCODER})")
    parser.add_argument("--seed", type=int, default=0, help="seed of the train/validation/test split")


def run(args: argparse.Namespace) -> int:
    doc = build_dataset(args.source, args.out, args.text_encoder, args.seed)
    sizes = ", ".join(f"{k} {len(v)} files / {doc['split_seconds'][k] / 60:.1f} min" for k, v in doc["splits"].items())
    print(f"wrote {len(doc['clips'])} clips to {args.out} ({sizes}); skipped {len(doc['skipped'])}")
    for item in doc["skipped"]:
        print(f"  skipped {item['stem']}: {item['reason']}")
    for item in doc["notes"]:
        print(f"  note on {item['stem']}: {item['note']}")
    return 0


def audio_stream(clip: Mapping[str, np.ndarray], kind: str) -> np.ndarray:
    """A clip's audio input for a model's audio kind ("mfcc", "mel+prosody", ...), as audio_frames orders it."""
    parts = [clip[part] for part in kind.split("+")]
    return parts[0] if len(parts) == 1 else np.concatenate(parts, axis=1)


def audio_statistics(stats: Mapping[str, Mapping[str, list[float]]], kind: str) -> dict[str, list[float]]:
    """Normalisation statistics of a stream or a combined audio kind ("mel+prosody"): its parts side by side."""
    parts = kind.split("+")
    return {key: [v for part in parts for v in stats[part][key]] for key in ("mean", "std")}
