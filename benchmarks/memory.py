"""Peak resident memory of the service at its default settings under the largest uploads it admits.

    python -m benchmarks.memory [--requests 10] [--seconds 300] [--rate 40000 --channels 2 --subtype PCM_16]
                                [--format bvh|json|jsonl] [--positions]

Starts `python -m app` on the committed default bundle, sends ``--requests`` at once, each a WAV of
``--seconds`` s (at most what fits in 48 MB, under the 50 MiB body limit), by default stereo 40 kHz 16-bit
(46 MB for 300 s), and prints the process's resident memory before and its peak (VmHWM) after. With the
defaults (2 workers + 8 waiting) 10 requests is the worst case admission allows. 8-bit samples
(``--subtype PCM_U8 --channels 8 --rate 96000``) are the most samples a body of that size holds.
"""

from __future__ import annotations

import argparse
import io
import sys
import tempfile
import threading
import time
from pathlib import Path

import httpx
import numpy as np
import soundfile as sf

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from tests.api.conftest import Server  # noqa: E402


def _status(pid: int) -> dict[str, int]:
    """VmRSS and VmHWM in MiB from /proc."""
    out = {}
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        key, _, value = line.partition(":")
        if key in ("VmRSS", "VmHWM"):
            out[key] = int(value.split()[0]) // 1024
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--requests", type=int, default=10)
    parser.add_argument("--seconds", type=float, default=300.0)
    parser.add_argument("--rate", type=int, default=40000)
    parser.add_argument("--channels", type=int, default=2)
    parser.add_argument("--subtype", default="PCM_16", help="a soundfile subtype: PCM_U8, PCM_16, PCM_24, FLOAT, ALAW")
    parser.add_argument("--format", default="bvh", choices=["bvh", "json", "jsonl"], help="what each request asks for")
    parser.add_argument("--positions", action="store_true", help="joint positions too (json, jsonl): the largest body")
    args = parser.parse_args()
    rate, width = args.rate, {"PCM_U8": 1, "ALAW": 1, "ULAW": 1, "PCM_16": 2, "PCM_24": 3}.get(args.subtype, 4)
    seconds = min(args.seconds, 48_000_000 / (rate * args.channels * width))
    t = np.arange(int(seconds * rate)) / rate
    voice = (0.3 * np.sin(2 * np.pi * 180 * t) * (0.5 + 0.5 * np.sin(2 * np.pi * 4 * t))).astype(np.float32)
    buffer = io.BytesIO()
    sf.write(buffer, np.repeat(voice[:, None], args.channels, axis=1), rate, subtype=args.subtype, format="WAV")
    wav = buffer.getvalue()
    with tempfile.TemporaryDirectory() as tmp:
        server = Server([sys.executable, "-m", "app", "--port", "{port}"], {"GESTURE_DATA_DIR": tmp})
        try:
            server.wait_ready(60)
            idle = _status(server.process.pid)
            statuses: list[int] = []

            def one() -> None:
                params = {"seed": 1, "format": args.format} | ({"positions": "true"} if args.positions else {})
                response = httpx.post(server.url + "/v1/gestures", files={"audio": ("s.wav", wav)},
                                      params=params, timeout=600)
                statuses.append(response.status_code)

            threads = [threading.Thread(target=one) for _ in range(args.requests)]
            start = time.perf_counter()
            for thread in threads:
                thread.start()
            for thread in threads:
                thread.join()
            elapsed = time.perf_counter() - start
            after = _status(server.process.pid)
        finally:
            server.stop()
    print(f"{args.requests} requests × {len(wav) / 2**20:.0f} MB ({seconds:.0f} s, {args.channels} channels, "
          f"{rate / 1000:g} kHz, {args.subtype}), format={args.format}{' with positions' if args.positions else ''}: "
          f"statuses {sorted(statuses)} in {elapsed:.1f} s")
    print(f"resident MiB: idle {idle['VmRSS']}, peak {after['VmHWM']}, after {after['VmRSS']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
