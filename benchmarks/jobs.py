"""A 20-item batch job of 10-s clips on the default bundle: one server (SQLite), then two replicas on Redis.

    python -m benchmarks.jobs [--items 20] [--seconds 10] [--repeat 3]

Times from POST /v1/jobs until the job has succeeded (polling every 20 ms), median of the repeats, and the
seconds of speech per second of wall time. Each server runs GESTURE_JOB_WORKERS=1 and the default settings;
the Redis run starts its own redis-server (Debian's package) on a free port.
"""

from __future__ import annotations

import argparse
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path

import httpx

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from tests.api.conftest import Server, speech_wav, words_json  # noqa: E402
from tests.fixtures.redis_server import redis_server  # noqa: E402


def _job_seconds(urls: list[str], files: list, repeat: int) -> list[float]:
    times = []
    for n in range(repeat):
        start = time.perf_counter()
        job = httpx.post(f"{urls[0]}/v1/jobs", params={"seed": n}, files=files, timeout=120).json()
        while httpx.get(f"{urls[n % len(urls)]}/v1/jobs/{job['id']}").json()["status"] in ("queued", "running"):
            time.sleep(0.02)
        times.append(time.perf_counter() - start)
    return times


def _servers(count: int, data: Path, env: dict[str, str]) -> list[Server]:
    servers = [Server([sys.executable, "-m", "app", "--port", "{port}"],
                      {"GESTURE_DATA_DIR": str(data), "GESTURE_JOB_WORKERS": "1"} | env) for _ in range(count)]
    for server in servers:
        server.wait_ready(60)
    return servers


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--items", type=int, default=20)
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    files = [("audio", (f"clip{n:02d}.wav", speech_wav(args.seconds, seed=n), "audio/wav")) for n in range(args.items)]
    files += [("transcript", (f"clip{n:02d}.json", words_json(int(args.seconds * 2.5), args.seconds), "text/plain"))
              for n in range(args.items)]
    speech = args.items * args.seconds
    print(f"{platform.processor() or platform.machine()}, {__import__('os').cpu_count()} CPUs; "
          f"{args.items} items × {args.seconds:g} s, default bundle, median of {args.repeat}")
    with tempfile.TemporaryDirectory() as tmp:
        for label, count, use_redis in (("one server, SQLite", 1, False), ("two replicas, Redis", 2, True)):
            data = Path(tmp) / label.replace(" ", "_").replace(",", "")
            data.mkdir()
            redis_cm = redis_server(data) if use_redis else iter([None])
            url = next(redis_cm)
            servers = _servers(count, data, {"GESTURE_JOBS_URL": url} if url else {})
            try:
                times = _job_seconds([s.url for s in servers], files, args.repeat)
            finally:
                for server in servers:
                    server.stop()
                for _ in redis_cm:
                    pass
            median = statistics.median(times)
            print(f"{label:<22} {median:6.2f} s   ({speech / median:5.0f} s of speech per second; "
                  f"runs: {', '.join(f'{t:.2f}' for t in times)})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
