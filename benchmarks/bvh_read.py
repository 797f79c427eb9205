"""Benchmark: write and read a one-hour 60 FPS BVH on a full GENEA-sized skeleton; prints the timings.

    python -m benchmarks.bvh_read                 # the real GENEA 2020 hierarchy when ../shared has it
    python -m benchmarks.bvh_read --joints 69     # a synthetic skeleton of 69 joints (GENEA release size)
    python -m benchmarks.bvh_read --minutes 10    # shorter
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from app.motion.bvh import Joint, Motion, Skeleton, read_bvh, write_bvh

REFERENCE = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "genea" / "sample_genea2020_skeleton.bvh"
ZXY = ("Zrotation", "Xrotation", "Yrotation")


def synthetic_skeleton(n_joints: int) -> Skeleton:
    """A root with 6 channels and a chain-of-chains of 3-channel joints, like GENEA's ZXY layout."""
    joints = [Joint("Hips", -1, np.array([0.0, 90.0, 0.0]), ("Xposition", "Yposition", "Zposition", *ZXY))]
    for i in range(1, n_joints):
        parent = 0 if i % 4 == 1 else i - 1  # chains of four joints hanging off the root
        joints.append(Joint(f"Joint{i}", parent, np.array([0.0, 5.0, 1.0]), ZXY))
    return Skeleton(joints)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--minutes", type=float, default=60.0)
    parser.add_argument("--fps", type=int, default=60)
    parser.add_argument("--joints", type=int, default=0, help="synthetic skeleton of N joints (0: the real one)")
    args = parser.parse_args()

    if args.joints == 0 and REFERENCE.is_file():
        skeleton, source = read_bvh(REFERENCE).skeleton, f"GENEA 2020 hierarchy ({REFERENCE.name})"
    else:
        skeleton, source = synthetic_skeleton(args.joints or 69), "synthetic"
    n_frames = round(args.minutes * 60 * args.fps)
    rng = np.random.default_rng(0)
    # Realistic magnitudes: rotations within ±180°, positions in cm, printed with 6 decimals.
    values = rng.uniform(-180.0, 180.0, (n_frames, skeleton.channel_count))
    motion = Motion(skeleton=skeleton, frame_time=1.0 / args.fps, values=values)
    print(f"skeleton: {source}, {len(skeleton.joints)} joints, {skeleton.channel_count} channels")
    print(f"frames: {n_frames} ({args.minutes:g} min at {args.fps} FPS), {values.size / 1e6:.1f} M values")

    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "bench.bvh"
        start, cpu = time.perf_counter(), time.process_time()
        text = write_bvh(motion)
        formatted, write_cpu = time.perf_counter(), time.process_time() - cpu
        path.write_text(text)
        written = time.perf_counter()
        del text
        size = path.stat().st_size
        print(
            f"write_bvh: {formatted - start:.2f} s format (CPU {write_cpu:.2f} s) "
            f"+ {written - formatted:.2f} s to disk ({size / 1e6:.0f} MB)"
        )
        start, cpu = time.perf_counter(), time.process_time()
        again = read_bvh(path)
        elapsed, read_cpu = time.perf_counter() - start, time.process_time() - cpu
        print(
            f"read_bvh:  {elapsed:.2f} s (CPU {read_cpu:.2f} s; {size / 1e6 / elapsed:.0f} MB/s, "
            f"{n_frames / elapsed:,.0f} frames/s)"
        )
    assert again.n_frames == n_frames and again.frame_time == motion.frame_time
    assert np.abs(again.values - values).max() <= 5e-7


if __name__ == "__main__":
    main()
