"""`python -m exporter ablate FEATURES --out DIR`: the paper's ablation table, trained alike and evaluated alike.

Each variant (full, no text, no audio, no GRU, no FiLM, and the audio-feature kinds) is the same training
configuration with one setting changed: trained into DIR/runs/NAME, exported into DIR/store/NAME, and all
evaluated together on FEATURES's test split (`exporter evaluate`, FGD included). The table is printed and
written as DIR/ablations.md and DIR/ablations.json.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import replace
from pathlib import Path
from typing import Any

from app.inference.generator import GestureModel
from exporter.errors import ExporterError
from exporter.evaluate import evaluate
from exporter.export import export_bundle
from exporter.model import ModelConfig
from exporter.train import TrainConfig, read_config, train

VARIANTS: dict[str, dict[str, Any]] = {
    "full": {},
    "no-text": {"use_text": False},
    "no-audio": {"use_audio": False},
    "no-gru": {"use_gru": False},
    "no-film": {"use_film": False},
    "mel": {"audio_kind": "mel"},
    "prosody": {"audio_kind": "prosody"},
    "mfcc+prosody": {"audio_kind": "mfcc+prosody"},
    "mel+prosody": {"audio_kind": "mel+prosody"},
}
METRICS = ("acceleration", "jerk", "rmse")


def variant_config(base: TrainConfig, change: dict[str, Any]) -> TrainConfig:
    """``base`` with one model setting changed (the audio width follows the audio kind)."""
    model = {k: v for k, v in base.model.to_dict().items() if not ("audio_kind" in change and k == "audio_dim")}
    return replace(base, model=ModelConfig.from_dict(model | change))


def ablate(features: Path, out: Path, base: TrainConfig, names: list[str], *, samples: int = 50,
           segment_seconds: float = 10.0, seed: int = 0, fgd_epochs: int = 30) -> dict[str, Any]:
    """Train, export and evaluate every named variant; returns the evaluation table (rows by variant)."""
    for name in names:
        train(features, out / "runs" / name, variant_config(base, VARIANTS[name]))
        export_bundle(out / "runs" / name, out / "store" / name, name=name, force=True)
    models = [GestureModel.load(out / "store" / name) for name in names]
    table = evaluate(models, features, samples, segment_seconds, seed, fgd_epochs)
    table[names[0]] = table.pop("model")  # the first bundle's row is called "model" by evaluate
    (out / "ablations.json").write_text(json.dumps(table, indent=1) + "\n", encoding="utf-8")
    (out / "ablations.md").write_text(markdown(table, names), encoding="utf-8")
    return table


def markdown(table: dict[str, Any], names: list[str]) -> str:
    """The paper's layout: one row per variant (and the ground truth, the mean pose), mean ± std."""
    lines = ["| variant | acceleration (cm/s²) | jerk (cm/s³) | RMSE (cm) | FGD |", "| --- | --- | --- | --- | --- |"]
    for row in ["ground_truth", *names, "mean_pose"]:
        values = table[row]
        cells = [f"{values[m]['mean']:.2f} ± {values[m]['std']:.2f}" for m in METRICS]
        fgd = f"{values['fgd']:.2f}" if "fgd" in values else "-"
        lines.append(f"| {row} | " + " | ".join(cells) + f" | {fgd} |")
    lines.append(f"\n{table['samples']} test segments of {table['segment_seconds']:g} s; every variant trained alike.")
    return "\n".join(lines) + "\n"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("features", type=Path, help="features folder (`exporter dataset`), with a test split")
    parser.add_argument("--out", type=Path, required=True, help="folder for runs/, store/ and the table")
    parser.add_argument("--config", help="TrainConfig every variant starts from, as JSON inline or a file")
    parser.add_argument("--epochs", type=int, help="epochs per variant (default: the config's)")
    parser.add_argument("--variants", default=",".join(VARIANTS),
                        help=f"comma-separated, first is the reference (default: {','.join(VARIANTS)})")
    parser.add_argument("--samples", type=int, default=50, help="test segments evaluated")
    parser.add_argument("--segment-seconds", type=float, default=10.0)
    parser.add_argument("--seed", type=int, default=0)


def run(args: argparse.Namespace) -> int:
    base = read_config(args.config) if args.config else TrainConfig()
    if args.epochs is not None:
        base = replace(base, epochs=args.epochs)
    names = list(dict.fromkeys(n.strip() for n in args.variants.split(",") if n.strip()))  # each once, in order
    unknown = [n for n in names if n not in VARIANTS]
    if unknown or not names:
        said = f"unknown variants {', '.join(unknown)}" if unknown else "no variant named"
        raise ExporterError(f"--variants: {said}; choose from {', '.join(VARIANTS)}")
    table = ablate(args.features, args.out, base, names, samples=args.samples,
                   segment_seconds=args.segment_seconds, seed=args.seed)
    print(markdown(table, names))
    return 0
