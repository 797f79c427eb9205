"""End-to-end latency of POST /v1/gestures through a real uvicorn server (`python -m app`) on loopback.

    python -m benchmarks.gestures_api [--seconds 30] [--repeat 5] [--model-store DIR] [--model NAME]

Without --model-store it builds the tiny test bundle in a temporary store. Prints, per format, the min and
median wall time of the whole request (upload, decode, features, generation, encoding, download) and, for
the streams, the time to the first frame.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import httpx

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from tests.api.conftest import Server, speech_wav, words_json  # noqa: E402


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=30.0)
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--model-store", type=Path)
    parser.add_argument("--model")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        store = args.model_store
        if store is None:
            from tests.fixtures.tiny_bundle import build_tiny_bundle

            store = Path(tmp)
            build_tiny_bundle(store, "tiny")
        server = Server([sys.executable, "-m", "app", "--port", "{port}", "--model-store", str(store)],
                        {"GESTURE_MAX_WORDS": "100000"})
        try:
            server.wait_ready(60)
            wav = speech_wav(args.seconds)
            words = words_json(int(args.seconds * 2.5), args.seconds)  # ~150 words a minute
            params = {"seed": 1} | ({"model": args.model} if args.model else {})
            with httpx.Client(base_url=server.url, timeout=300) as client:
                name = client.get("/health/ready").json()["default_model"]
                print(f"model {args.model or name}, {args.seconds:g} s of audio, {len(words)} bytes of transcript")
                for fmt in ("bvh", "json", "jsonl"):
                    totals, firsts = [], []
                    for _ in range(args.repeat + 1):  # the first run warms up
                        t0 = time.perf_counter()
                        first = None
                        with client.stream("POST", "/v1/gestures", params=params | {"format": fmt},
                                           files={"audio": ("s.wav", wav), "transcript": ("w.json", words)}) as r:
                            r.raise_for_status()
                            for n, _line in enumerate(r.iter_lines()):
                                if n == 1 and first is None:
                                    first = time.perf_counter() - t0
                        totals.append(time.perf_counter() - t0)
                        firsts.append(first)
                    totals, firsts = totals[1:], firsts[1:]
                    line = f"  {fmt:5s} total min {min(totals):.3f} s  median {statistics.median(totals):.3f} s"
                    if fmt == "jsonl":
                        line += f"  first frame median {statistics.median(firsts):.3f} s"
                    print(line)
        finally:
            server.stop()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
