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
from app.motion.joints import FPS, UPPER_BODY_JOINTS, driven_joints
from app.motion.kinematics import feature_positions
from app.motion.units import converted_note, in_centimetres
from exporter.dataset import find_clips
from exporter.errors import ExporterError
from exporter.metrics import acceleration, jerk, speed, summarise

# Real conversational motion capture, 15 upper-body joints hip-centred at 20 FPS (the ranges a demo corpus is
# made to fall in; the paper's Trinity ground truth is acceleration 144.7, jerk 2,322).
MIN_FRAMES = 4  # the metrics' third difference needs four frames
HUMAN = {"speed": (12.0, 20.0), "acceleration": (110.0, 180.0), "jerk": (1750.0, 2900.0)}


def corpus_statistics(data: Path) -> dict:
    """Mean ± std over clips of each metric, and the number of clips."""
    files = [data] if data.is_file() else [c.motion for c in find_clips(data)[0]]
    if not files:
        raise ExporterError(f"no BVH motion under {data}")
    values: dict[str, list[float]] = {name: [] for name in HUMAN}
    skipped: list[dict[str, str]] = []
    notes: list[dict[str, str]] = []
    for path in files:
        try:
            read = read_bvh(path)  # its errors name the file
            motion, unit = in_centimetres(read)
            driven_joints(motion.skeleton, UPPER_BODY_JOINTS)  # what `dataset` refuses is not measured either
            features = motion_features(motion)
            if len(features) < MIN_FRAMES:
                raise ValueError(f"the clip is {len(features)} frames long at {FPS} FPS; jerk, a third difference, "
                                 f"needs at least {MIN_FRAMES}")
            positions = feature_positions(features, motion)
            figures = {name: metric(positions, FPS) for name, metric in (("speed", speed), ("acceleration", acceleration),
                                                                         ("jerk", jerk))}
        except (GestureError, ValueError) as exc:  # unreadable, joints it lacks, or too few frames
            skipped.append({"file": str(path), "reason": str(exc)})
            continue
        if unit != "cm":
            notes.append({"file": str(path), "note": converted_note(unit, read)})
        for name, value in figures.items():
            values[name].append(value)
    if not values["speed"]:
        if data.is_file():  # read_bvh's own messages name the file already
            reason = skipped[0]["reason"]
            raise ExporterError(reason if reason.startswith(str(data)) else f"{data}: {reason}")
        raise ExporterError(f"no usable motion under {data}: " + "; ".join(f"{s['file']}: {s['reason']}" for s in skipped[:3]))
    return ({name: summarise(v) for name, v in values.items()}
            | {"clips": len(values["speed"]), "skipped": skipped, "notes": notes})


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("data", type=Path, help="GENEA-layout folder (Motion/*.bvh with its audio) or one BVH")
    parser.add_argument("--json", type=Path, help="also write the statistics as JSON here")


def run(args: argparse.Namespace) -> int:
    table = corpus_statistics(args.data)
    units = {"speed": "cm/s", "acceleration": "cm/s²", "jerk": "cm/s³"}
    print(f"{table['clips']} clips of {args.data}")
    for note in table["notes"]:
        print(f"  {note['file']}: {note['note']}")
    for skip in table["skipped"]:
        print(f"  {skip['file']}: skipped: {skip['reason']}")
    for name, (low, high) in HUMAN.items():
        value = table[name]
        inside = "inside" if low <= value["mean"] <= high else "OUTSIDE"
        print(f"{name:<13}{value['mean']:>9.1f} ± {value['std']:<8.1f} {units[name]:<6}  human {low:g}–{high:g}: {inside}")
    if args.json:
        args.json.write_text(json.dumps(table, indent=1))
    return 0
