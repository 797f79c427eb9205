"""A bounded load against a real server: 500 mixed requests at concurrency 32, three times.

Only 200 or 503 with Retry-After come back; liveness keeps answering (probed from its own process, as a
kubelet would); resident memory stays flat. The figures are printed (run with -s to see them).

The load comes from its own process at a lower CPU priority (nice 10). On a two-core machine a load
generator at equal priority takes the cores the server would have in a deployment, where clients run on
other machines: with 32 client threads at equal priority this test measured liveness p99 97-161 ms, with the
load yielding 19-26 ms. The probe runs at normal priority, as a kubelet does.
"""

from __future__ import annotations

import json
import statistics
import subprocess
import sys
from pathlib import Path

import httpx
import pytest

from tests.api.conftest import SERVER_ENV, Server

REQUESTS, CONCURRENCY, RUNS = 500, 32, 3
PROBE = """
import sys, time, httpx
with httpx.Client(base_url=sys.argv[1], timeout=10) as client:
    while True:
        start = time.perf_counter()
        assert client.get("/health/live").status_code == 200
        print(time.perf_counter() - start, flush=True)
        time.sleep(0.02)
"""
LOAD = """
import json, os, random, sys
from concurrent.futures import ThreadPoolExecutor
import httpx
from tests.api.conftest import speech_wav, words_json

os.nice(10)
url, requests, concurrency = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
clips = {s: speech_wav(s, seed=int(s)) for s in (1.0, 3.0, 8.0)}
rng = random.Random(0)
plans = [(rng.choice(list(clips)), rng.choice(["bvh", "json", "jsonl", "sse"]), rng.random() < 0.5)
         for _ in range(requests)]

def one(plan):
    seconds, fmt, with_words = plan
    files = {"audio": ("s.wav", clips[seconds], "audio/wav")}
    if with_words:
        files["transcript"] = ("t.json", words_json(int(seconds * 2), seconds).encode(), "text/plain")
    response = httpx.post(url + "/v1/gestures", params={"format": fmt, "seed": 1}, files=files, timeout=60)
    return response.status_code, response.headers.get("Retry-After")

with ThreadPoolExecutor(concurrency) as pool:
    print(json.dumps(list(pool.map(one, plans))))
"""
ROOT = Path(__file__).resolve().parents[2]


def _rss(url: str) -> float:
    text = httpx.get(url + "/metrics").text
    line = next(l for l in text.splitlines() if l.startswith("process_resident_memory_bytes"))
    return float(line.split()[1]) / 2**20


@pytest.mark.slow
def test_load_mixed_requests_only_200_or_503_and_liveness_stays_fast(model_store: Path, tmp_path: Path) -> None:
    srv = Server([sys.executable, "-m", "app", "--port", "{port}", "--model-store", str(model_store),
                  "--default-model", "tiny"], SERVER_ENV | {"GESTURE_DATA_DIR": str(tmp_path)})
    srv.wait_ready()
    try:
        memory = [_rss(srv.url)]
        for _ in range(RUNS):
            prober = subprocess.Popen([sys.executable, "-c", PROBE, srv.url], stdout=subprocess.PIPE, text=True)
            load = subprocess.run([sys.executable, "-c", LOAD, srv.url, str(REQUESTS), str(CONCURRENCY)],
                                  capture_output=True, text=True, cwd=ROOT, timeout=600, check=True)
            results = [tuple(r) for r in json.loads(load.stdout)]
            prober.terminate()
            probes = [float(line) for line in prober.communicate()[0].split()]
            statuses = {status for status, _ in results}
            assert statuses <= {200, 503}, statuses
            assert all(retry for status, retry in results if status == 503)
            assert sum(status == 200 for status, _ in results) > REQUESTS // 10
            cuts = statistics.quantiles(probes, n=100)
            p99 = cuts[98]
            print(f"run: {sum(s == 200 for s, _ in results)} × 200, {sum(s == 503 for s, _ in results)} × 503, "
                  f"liveness p50 {cuts[49] * 1000:.1f} / p99 {p99 * 1000:.1f} / max {max(probes) * 1000:.1f} ms "
                  f"over {len(probes)} probes")
            assert len(probes) > 20 and p99 < 0.3  # the target is 100 ms (measured 19-26 ms); the bound leaves room for a noisy CI box
            memory.append(_rss(srv.url))
        print("resident MiB:", " → ".join(f"{m:.0f}" for m in memory))
        assert memory[-1] - memory[1] < 40  # flat after the first run has warmed the caches
    finally:
        srv.stop()
