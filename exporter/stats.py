"""`python -m exporter stats DATA`: how a corpus moves, measured by the code that evaluates models.

Mean speed, acceleration and jerk of the 15 driven joints (hip-centred, cm, at the model's 20 FPS) of every
clip of a GENEA-layout folder (or of one BVH file), beside the figures of real conversational motion.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from app.errors import GestureError
from app.motion.bvh import read_bvh
from app.motion.features import motion_features
from app.motion.joints import FPS
from app.motion.kinematics import feature_positions
from exporter.dataset import find_clips
from exporter.errors import ExporterError
from exporter.metrics import acceleration, jerk, speed, summarise

# Real conversational motion capture, 15 upper-body joints hip-centred at 20 FPS (the ranges a demo corpus is
# made to fall in; the paper's Trinity ground truth is acceleration 144.7, jerk 2,322).
HUMAN = {"speed": (12.0, 20.0), "acceleration": (110.0, 180.0), "jerk": (1750.0, 2900.0)}


def corpus_statistics(data: Path) -> dict:
    """Mean ± std over clips of each metric, and the number of clips."""
    files = [data] if data.is_file() else [c.motion for c in find_clips(data)[0]]
    if not files:
        raise ExporterError(f"no BVH motion under {data}")
    values: dict[str, list[float]] = {name: [] for name in HUMAN}
    for path in files:
        motion = read_bvh(path)  # its errors name the file
        try:
            positions = feature_positions(motion_features(motion), motion)
            figures = {name: metric(positions, FPS) for name, metric in (("speed", speed), ("acceleration", acceleration),
                                                                         ("jerk", jerk))}
        except (GestureError, ValueError) as exc:  # joints it lacks, or too few frames for a third difference
            raise ExporterError(f"{path}: {exc}") from exc
        for name, value in figures.items():
            values[name].append(value)
    return {name: summarise(v) for name, v in values.items()} | {"clips": len(files)}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("data", type=Path, help="GENEA-layout folder (Motion/*.bvh with its audio) or one BVH")
    parser.add_argument("--json", type=Path, help="also write the statistics as JSON here")


def run(args: argparse.Namespace) -> int:
    table = corpus_statistics(args.data)
    units = {"speed": "cm/s", "acceleration": "cm/s²", "jerk": "cm/s³"}
    print(f"{table['clips']} clips of {args.data}")
    for name, (low, high) in HUMAN.items():
        value = table[name]
        inside = "inside" if low <= value["mean"] <= high else "OUTSIDE"
        print(f"{name:<13}{value['mean']:>9.1f} ± {value['std']:<8.1f} {units[name]:<6}  human {low:g}–{high:g}: {inside}")
    if args.json:
        args.json.write_text(json.dumps(table, indent=1))
    return 0
