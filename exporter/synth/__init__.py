"""`python -m exporter synth OUT --minutes M --seed S`: a demo corpus in the GENEA layout.

Real Trinity / GENEA data cannot be redistributed, so the committed default model is trained on this:
OUT/Audio/<stem>.wav (mono PCM16 at the service's sample rate), OUT/Motion/<stem>.bvh (60 FPS, GENEA 2020
joint names, ZXY channels) and OUT/Transcripts/<stem>.json (the service's [{"word","start","end"}] with the
exact word times). Speech is espeak-ng when installed (whole sentences where its library loads), else a
built-in synthesiser; gestures follow both the
words and the loudness of the synthesised sound (see exporter.synth.gestures). Same seed, same bytes.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import soundfile as sf

from app.motion.bvh import write_bvh
from exporter.synth.gestures import gesture_motion
from exporter.arguments import positive
from exporter.errors import ExporterError
from exporter.synth.sentences import SentenceVoice
from exporter.synth.sentences import load as load_sentence_voice
from exporter.synth.speech import (
    ENGINES,
    SAMPLE_RATE,
    EspeakVoice,
    Speech,
    espeak_path,
    resolve_engine,
    speak,
)

MIN_CLIP_SECONDS = 2.0  # a remainder shorter than this is dropped rather than written as a clip


def clip_durations(minutes: float, clip_seconds: float) -> list[float]:
    """Whole clips of ``clip_seconds`` and one shorter remainder clip, totalling ``minutes``."""
    if minutes <= 0 or clip_seconds < MIN_CLIP_SECONDS:
        raise ValueError(f"need minutes > 0 and clip_seconds >= {MIN_CLIP_SECONDS}, got {minutes}, {clip_seconds}")
    total = minutes * 60.0
    whole = math.floor(total / clip_seconds + 1e-9)
    durations = [clip_seconds] * whole
    rest = round(total - whole * clip_seconds, 6)
    if rest >= MIN_CLIP_SECONDS or not durations:
        durations.append(max(rest, MIN_CLIP_SECONDS))
    return durations


def transcript_json(speech: Speech) -> str:
    """The service's transcript JSON: [{"word", "start", "end"}] in seconds."""
    # One word per line: readable and diffable, still plain JSON.
    lines = [json.dumps({"word": w.text, "start": w.start, "end": w.end}) for w in speech.words]
    return "[\n" + ",\n".join(f"  {line}" for line in lines) + "\n]\n"


def synth_clip(out: Path, stem: str, duration: float, rng: np.random.Generator, voice: EspeakVoice | None,
               sentences: SentenceVoice | None = None) -> Speech:
    """Write one clip's WAV, BVH and transcript; audio and motion have the same length (to a frame)."""
    spoken = speak(duration, rng, voice, sentences)
    motion = gesture_motion(spoken, duration, rng)
    sf.write(out / "Audio" / f"{stem}.wav", spoken.samples, SAMPLE_RATE, subtype="PCM_16")
    (out / "Motion" / f"{stem}.bvh").write_text(write_bvh(motion, decimals=4), encoding="utf-8")
    (out / "Transcripts" / f"{stem}.json").write_text(transcript_json(spoken), encoding="utf-8")
    return spoken


def synth_corpus(
    out: Path,
    minutes: float,
    seed: int,
    clip_seconds: float = 60.0,
    *,
    speech: str = "auto",
    progress: Callable[[str], None] | None = None,
) -> list[Path]:
    """Write about ``minutes`` of corpus under ``out``; returns the WAV paths, one per clip (motion and
    transcript share the stem). Each clip has its own random stream, derived from (seed, clip index)."""
    engine = resolve_engine(speech)
    out = Path(out)
    held = [p for folder in ("Audio", "Motion", "Transcripts") if (out / folder).is_dir() for p in (out / folder).iterdir()]
    if held:  # `dataset` would read the earlier clips with these as one corpus
        raise ExporterError(f"{out} already holds a corpus ({len(held)} files in Audio/, Motion/, Transcripts/); "
                            "give a new folder, or remove that one first.")
    for folder in ("Audio", "Motion", "Transcripts"):
        (out / folder).mkdir(parents=True, exist_ok=True)
    durations = clip_durations(minutes, clip_seconds)
    paths: list[Path] = []
    with tempfile.TemporaryDirectory(prefix="synth-espeak-") as workdir:
        # One voice for the corpus, so each distinct (word, rate, pitch) runs espeak-ng once.
        voice = EspeakVoice(espeak_path() or "", Path(workdir)) if engine == "espeak" else None
        sentences = load_sentence_voice() if engine == "espeak" else None  # whole sentences where the library loads
        for index, duration in enumerate(durations):
            began = time.perf_counter()
            stem = f"Synth_{seed}_{index + 1:03d}"
            spoken = synth_clip(out, stem, duration, np.random.default_rng([seed, index]), voice, sentences)
            paths.append(out / "Audio" / f"{stem}.wav")
            if progress is not None:
                progress(f"[{index + 1}/{len(durations)}] {stem}: {duration:.1f} s, {len(spoken.words)} words, "
                         f"{engine} speech, {time.perf_counter() - began:.1f} s")
    return paths


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("out", type=Path, help="folder to write Audio/, Motion/ and Transcripts/ into")
    parser.add_argument("--minutes", type=positive, default=10.0, help="total length of speech (default 10)")
    parser.add_argument("--seed", type=int, default=0, help="random seed; the same seed writes the same bytes")
    parser.add_argument("--clip-seconds", type=positive, default=60.0, help="length of each clip (default 60)")
    parser.add_argument("--speech", choices=ENGINES, default="auto",
                        help="voice: espeak-ng if installed (auto), espeak (required) or the builtin synthesiser")


def run(args: argparse.Namespace) -> int:
    try:
        paths = synth_corpus(args.out, args.minutes, args.seed, args.clip_seconds, speech=args.speech,
                             progress=lambda line: print(line, flush=True))
    except (ValueError, RuntimeError) as exc:
        print(f"synth: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {len(paths)} clips to {args.out}")
    return 0
