"""Time of each step of one request for a 30-second utterance, warm, on this machine.

Run: python -m benchmarks.pipeline [--seconds 30] [--repeats 15] [--model model_store/NAME]

Steps: WAV decode (44.1 kHz stereo PCM16 → 16 kHz mono), transcript parsing, MFCC, text features (the
committed ONNX text encoder, about 2.7 words a second), the generator (speech encoder once, pose
decoder per frame) when a bundle is found, and BVH writing of the full skeleton at 30 FPS.
"""

from __future__ import annotations

import argparse
import io
import json
from pathlib import Path

import soundfile as sf

from app.inference import GestureModel
from app.motion.bvh import write_bvh
from app.motion.features import features_to_motion
from app.speech.acoustic import mfcc_frames
from app.speech.audio import decode_wav, frame_count
from app.speech.text import TextEncoder, text_frames
from app.speech.transcripts import parse_transcript
from benchmarks.timing import print_steps, speechlike

STORE = Path(__file__).resolve().parents[1] / "model_store"
WORDS = "so I think that all of you know this is not the whole story but here we go".split()


def transcript_json(seconds: float, rate: float = 2.7) -> str:
    """Service JSON with a word every 1/rate seconds, each lasting 80 % of its slot."""
    slot = 1.0 / rate
    words = [
        {"word": WORDS[i % len(WORDS)], "start": round(i * slot, 3), "end": round(i * slot + 0.8 * slot, 3)}
        for i in range(int(seconds * rate))
    ]
    return json.dumps(words)


def find_bundle(explicit: Path | None) -> Path | None:
    if explicit is not None:
        return explicit
    bundles = sorted(p.parent for p in STORE.glob("*/manifest.json"))
    return bundles[0] if bundles else None


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=30.0)
    parser.add_argument("--repeats", type=int, default=15)
    parser.add_argument("--model", type=Path, help="bundle folder (default: the first in model_store/)")
    args = parser.parse_args()

    buffer = io.BytesIO()
    sf.write(buffer, speechlike(args.seconds, 44100, 2), 44100, subtype="PCM_16", format="WAV")
    wav, words = buffer.getvalue(), transcript_json(args.seconds)
    audio = decode_wav(wav)
    transcript = parse_transcript(words, duration=audio.duration)
    n = frame_count(audio.duration)
    encoder = TextEncoder.load(STORE / "text-encoders" / "all-minilm-l6-v2")

    def features() -> None:
        decoded = decode_wav(wav)
        parsed = parse_transcript(words, duration=decoded.duration)
        mfcc_frames(decoded)
        text_frames(parsed, n, encoder)

    steps = {
        "decode_wav (44.1 kHz stereo -> 16 kHz mono)": lambda: decode_wav(wav),
        "parse_transcript": lambda: parse_transcript(words, duration=audio.duration),
        "mfcc_frames (26)": lambda: mfcc_frames(audio),
        f"text_frames ({len(transcript.words)} words, MiniLM int8)": lambda: text_frames(transcript, n, encoder),
        "all feature extraction (the four above)": features,
    }
    bundle = find_bundle(args.model)
    if bundle is not None:
        model = GestureModel.load(bundle)
        speech = model.speech_features(audio, transcript)
        motion = model.generate_all(speech, 0)
        steps |= {
            f"speech encoder ({bundle.name}, {n} frames)": lambda: model.encode(speech, 0),
            "speech encoder + pose decoder loop": lambda: model.generate_all(speech, 0),
            "features_to_motion at 30 FPS": lambda: features_to_motion(motion, model.template, out_fps=30),
            "write_bvh (full skeleton, 30 FPS)": lambda: write_bvh(features_to_motion(motion, model.template, out_fps=30)),
        }
    title = f"{args.seconds:g} s utterance" + ("" if bundle else " (no bundle found: generator not timed)")
    print_steps(title, steps, args.repeats)


if __name__ == "__main__":
    main()
