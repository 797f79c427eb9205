"""Does a bundle react to words? Mean distance between the hands when every word of a clip is replaced.

Run: python -m benchmarks.word_gestures CORPUS [--model model_store/demo] [--seeds 3]

CORPUS is a GENEA-layout folder with service-JSON transcripts (`exporter synth` writes one); its first clip's
audio is kept and every word is replaced by a probe word at the same times. The demo corpus spreads the arms
on "all"/"big" and brings a hand to the chest on "me", so a model that learned from the words shows it here.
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

PROBES = (None, "the", "all", "big", "me", "you", "no")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("corpus", type=Path)
    parser.add_argument("--model", type=Path, default=Path(__file__).resolve().parents[1] / "model_store" / "demo")
    parser.add_argument("--seeds", type=int, default=3)
    args = parser.parse_args()
    model = GestureModel.load(args.model)
    wav = sorted((args.corpus / "Audio").glob("*.wav"))[0]
    audio = decode_wav(wav)
    words = json.loads((args.corpus / "Transcripts" / f"{wav.stem}.json").read_text())
    left, right = model.joints.index("LeftHand"), model.joints.index("RightHand")
    print(f"{model.name} on {wav.name} ({audio.duration:.0f} s, {len(words)} words), {args.seeds} seeds")
    for probe in PROBES:
        replaced = [dict(w, word=probe) if probe else w for w in words]
        speech = model.speech_features(audio, parse_transcript(json.dumps(replaced), duration=audio.duration))
        distances = [
            np.linalg.norm(p[:, left] - p[:, right], axis=-1).mean()
            for p in (feature_positions(model.generate_all(speech, seed), model.template) for seed in range(args.seeds))
        ]
        print(f"  {probe or '(original words)':>18}: hands {np.mean(distances):6.1f} cm apart")


if __name__ == "__main__":
    main()
