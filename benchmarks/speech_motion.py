"""How a bundle moves on speech it was never trained on: speed, acceleration, jerk, frozen joints, seeds.

Run: python -m benchmarks.speech_motion WAV TRANSCRIPT [--model model_store/demo ...] [--seeds 3] [--json F] [--record]

There is no true motion for such speech, so the figures are set beside the paper's Trinity ground truth
(acceleration 144.7 cm/s², jerk 2,322 cm/s³: 15 upper-body joints at 20 FPS, exporter.metrics). A joint is
frozen when its rotation turns less than ``FROZEN_DEG_PER_S`` (rotation, not position: hip-centred, the
first spine joint's position never moves whatever it does); two seeds should give visibly different motion.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from app.inference import GestureModel
from app.motion.kinematics import feature_positions
from app.speech.audio import decode_wav
from app.speech.transcripts import parse_transcript
from exporter.evaluate import record_metrics
from exporter.metrics import acceleration, hands_apart, jerk, speed

TRINITY = {"acceleration": 144.7, "jerk": 2322.0}  # the paper's Table II, ground truth
FROZEN_DEG_PER_S = 0.2  # a joint that turns less than a degree in five seconds of speech is not moving


def speech_motion(model: GestureModel, wav: Path, transcript: Path, seeds: int) -> dict:
    """Mean figures over ``seeds`` runs, the slowest joint's turning and how far apart seeds 1 and 2 move the hands."""
    audio = decode_wav(wav.read_bytes())
    words = parse_transcript(transcript.read_bytes(), duration=audio.duration)
    features = model.speech_features(audio, words)
    poses = [model.generate_all(features, seed) for seed in range(1, seeds + 1)]  # (frames, joints × 3) expmaps
    runs = [feature_positions(p, model.template) for p in poses]
    figures = {name: float(np.mean([metric(p, model.fps) for p in runs]))
               for name, metric in (("speed", speed), ("acceleration", acceleration), ("jerk", jerk))}
    # Degrees turned per second, per joint: the change of its exponential map (its rotation angle for small steps).
    rotations = poses[0].reshape(len(poses[0]), len(model.joints), 3)
    turning = np.degrees(np.linalg.norm(np.diff(rotations, axis=0), axis=-1).sum(axis=0)) / audio.duration
    slowest = int(np.argmin(turning))
    return figures | {
        "acceleration_vs_trinity": figures["acceleration"] / TRINITY["acceleration"],
        "jerk_vs_trinity": figures["jerk"] / TRINITY["jerk"],
        "slowest_joint": model.joints[slowest], "slowest_joint_deg_per_s": float(turning[slowest]),
        "frozen_joints": [model.joints[i] for i in np.flatnonzero(turning < FROZEN_DEG_PER_S)],
        "seeds_apart_cm": hands_apart(runs[0], runs[1], model.joints) if seeds > 1 else 0.0,
        "seconds": audio.duration, "words": len(words.words), "seeds": seeds,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("wav", type=Path)
    parser.add_argument("transcript", type=Path, help="any transcript format the service reads (TextGrid, JSON, ...)")
    parser.add_argument("--model", type=Path, action="append",
                        help="bundle folder (repeatable; default model_store/demo)")
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--json", type=Path, help="also write the figures here")
    parser.add_argument("--record", action="store_true",
                        help="store each bundle's figures in its manifest.json under metrics.real_speech")
    args = parser.parse_args()
    bundles = args.model or [Path(__file__).resolve().parents[1] / "model_store" / "demo"]
    table = {}
    for folder in bundles:
        model = GestureModel.load(folder)
        r = table[str(folder)] = speech_motion(model, args.wav, args.transcript, max(1, args.seeds))
        print(f"{model.name} on {args.wav.name} ({r['seconds']:.1f} s, {r['words']} words, {r['seeds']} seeds): "
              f"speed {r['speed']:.1f} cm/s, acceleration {r['acceleration']:.1f} cm/s² "
              f"({r['acceleration_vs_trinity']:.2f}× Trinity), jerk {r['jerk']:.0f} cm/s³ "
              f"({r['jerk_vs_trinity']:.2f}×), slowest joint {r['slowest_joint']} "
              f"{r['slowest_joint_deg_per_s']:.2f} °/s, frozen {r['frozen_joints'] or 'none'}, "
              f"seeds 1 and 2: hands {r['seeds_apart_cm']:.1f} cm apart")
        if args.record:
            record_metrics(folder, {"real_speech": r | {"audio": args.wav.name, "transcript": args.transcript.name}})
    if args.json:
        args.json.write_text(json.dumps(table, indent=1))


if __name__ == "__main__":
    main()
