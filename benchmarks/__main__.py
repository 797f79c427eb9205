"""`python -m benchmarks`: the service's performance figures, measured through a real server.

    python -m benchmarks [--repeat 7] [--json benchmark-results.json] [--model-store model_store] [--quick]
                         [--set GESTURE_ENCODER_THREADS=1 ...]

Starts `python -m app` on the default bundle (loopback HTTP, the same machine), and prints each figure of
the README's Performance table: warm medians of repeated runs, with the cold first request beside them.
Peak memory is read from a fresh server that served one 299-s request (Linux VmHWM). The torch-eager
figure runs the same bundle's weights in torch, in this process, on the same features; the floor is
the speech encoder's work at this core's float32 MatMul rate (benchmarks.encoder_floor). Everything is
also written as JSON with the machine it ran on.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import httpx

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
from benchmarks.encoder_floor import floor  # noqa: E402
from tests.api.conftest import Server, speech_wav, words_json  # noqa: E402

WORDS_PER_SECOND = 2.5  # about 150 words a minute


def machine() -> dict[str, Any]:
    """What the figures were measured on."""
    cpu = next((line.split(":", 1)[1].strip() for line in Path("/proc/cpuinfo").read_text().splitlines()
                if line.startswith("model name")), platform.processor()) if Path("/proc/cpuinfo").exists() else ""
    import onnxruntime

    return {"cpu": cpu, "cores": os.cpu_count(), "python": platform.python_version(), "system": platform.platform(),
            "onnxruntime": onnxruntime.__version__, "load_average": round(os.getloadavg()[0], 2)}


class Client:
    """Requests of one kind against the server: a WAV of `seconds` and its transcript."""

    def __init__(self, url: str, seconds: float) -> None:
        self.http = httpx.Client(base_url=url, timeout=600)
        self.files = {"audio": ("speech.wav", speech_wav(seconds)),
                      "transcript": ("words.json", words_json(int(seconds * WORDS_PER_SECOND), seconds))}
        self.seconds = seconds

    def request(self, **params: Any) -> tuple[float, float | None]:
        """(total seconds, seconds to the first frame of a stream or None)."""
        start = time.perf_counter()
        first = None
        with self.http.stream("POST", "/v1/gestures", params={"seed": 1, **params}, files=self.files) as response:
            response.raise_for_status()
            if params.get("format") in ("jsonl", "sse"):
                for line in response.iter_lines():
                    if first is None and '"type":"frame"' in line:
                        first = time.perf_counter() - start
            else:
                response.read()
        return time.perf_counter() - start, first


def repeated(run: Callable[[], tuple[float, float | None]], repeat: int) -> dict[str, float]:
    """Cold first run, then the median (and min) of `repeat` warm runs, in milliseconds."""
    cold_total, cold_first = run()
    totals, firsts = [], []
    for _ in range(repeat):
        total, first = run()
        totals.append(total)
        firsts.append(first)
    out = {"cold_ms": cold_total * 1e3, "median_ms": statistics.median(totals) * 1e3, "min_ms": min(totals) * 1e3}
    if firsts[0] is not None:
        out |= {"first_frame_cold_ms": (cold_first or 0) * 1e3,
                "first_frame_median_ms": statistics.median(f for f in firsts if f is not None) * 1e3}
    return out


def start_server(store: Path, data: Path, env: dict[str, str] | None = None) -> tuple[Server, float]:
    server = Server([sys.executable, "-m", "app", "--port", "{port}", "--model-store", str(store)],
                    {"GESTURE_DATA_DIR": str(data), "GESTURE_QUEUE_SIZE": "16", **(env or {})})
    start = time.perf_counter()
    server.wait_ready(120)
    return server, time.perf_counter() - start


def peak_rss_mb(pid: int) -> float:
    """Peak resident memory of a process (VmHWM), in MB."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def throughput(url: str, seconds: float, concurrency: int, requests: int) -> float:
    """Seconds of speech turned into BVH per wall second with `concurrency` clients."""
    clients = [Client(url, seconds) for _ in range(concurrency)]
    for c in clients:
        c.request(format="bvh")  # warm
    start = time.perf_counter()
    with ThreadPoolExecutor(concurrency) as pool:
        list(pool.map(lambda i: clients[i % concurrency].request(format="bvh"), range(requests)))
    return requests * seconds / (time.perf_counter() - start)


def torch_eager(store: Path, model_name: str, seconds: float, repeat: int) -> dict[str, float]:
    """The bundle's generator in torch eager vs the runtime's ONNX path: same weights, features, seed, threads.

    Two torch figures: the model's own code (windows batched as in the export) and the per-window nn.GRU
    that the paper's model literally computes.
    """
    import numpy as np
    import torch

    from app.inference import GestureModel
    from app.inference.features import SpeechFeatures
    from app.inference.generator import noise_for
    from exporter.reexport import generator_from_bundle

    threads = torch.get_num_threads()
    folder = store / model_name
    model = GestureModel.load(folder, threads=threads)  # as the service runs a request that is alone
    generator = generator_from_bundle(folder)
    frames = int(seconds * model.fps)
    rng = np.random.default_rng(0)
    dims = model.manifest["features"]
    speech = SpeechFeatures(rng.standard_normal((frames, dims["text_dim"]), dtype=np.float32),
                            rng.standard_normal((frames, dims["audio_dim"]), dtype=np.float32), seconds)
    noise = torch.from_numpy(noise_for(1, frames, model.noise_dim, model.noise_correlation))[None]
    text, audio = torch.from_numpy(speech.text)[None], torch.from_numpy(speech.audio)[None]

    def timed(step: Callable[[], object]) -> float:
        step()
        runs = []
        for _ in range(repeat):
            start = time.perf_counter()
            step()
            runs.append(time.perf_counter() - start)
        return statistics.median(runs) * 1e3

    onnx_ms = timed(lambda: model.generate_all(speech, 1))
    with torch.inference_mode():
        torch_ms = timed(lambda: generator.generate(text, audio, noise))
        naive_ms = timed(lambda: generator.generate(text, audio, noise, naive=True))
    return {"onnx_ms": onnx_ms, "torch_ms": torch_ms, "ratio": torch_ms / onnx_ms, "torch_naive_ms": naive_ms,
            "naive_ratio": naive_ms / onnx_ms, "threads": threads}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=7, help="warm runs per figure (median reported)")
    parser.add_argument("--json", type=Path, default=Path("benchmark-results.json"), help="where to write the figures")
    parser.add_argument("--model-store", type=Path, default=REPO / "model_store")
    parser.add_argument("--quick", action="store_true", help="fewer runs and no 299-s figures (a smoke run)")
    parser.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                        help="a service setting for the servers started, e.g. GESTURE_ENCODER_THREADS=1")
    args = parser.parse_args()
    env = dict(item.split("=", 1) for item in args.set)
    repeat = 2 if args.quick else args.repeat
    results: dict[str, Any] = {"machine": machine(), "repeat": repeat, "settings": env}
    with tempfile.TemporaryDirectory() as tmp:
        starts = []
        for _ in range(1 if args.quick else 3):
            server, seconds = start_server(args.model_store, Path(tmp) / f"data{len(starts)}", env)
            starts.append(seconds)
            if len(starts) < (1 if args.quick else 3):
                server.stop()
        results["start_to_ready_ms"] = statistics.median(starts) * 1e3
        try:
            model = httpx.get(server.url + "/health/ready").json()["default_model"]
            results["model"] = model
            short = Client(server.url, 30.0)
            for name, params in (("bvh_30s", {"format": "bvh"}), ("json_30s", {"format": "json"}),
                                 ("jsonl_30s", {"format": "jsonl"}), ("sse_30s", {"format": "sse"}),
                                 ("jsonl_positions_30s", {"format": "jsonl", "positions": "true"})):
                results[name] = repeated(lambda: short.request(**params), repeat)
            if not args.quick:
                long = Client(server.url, 299.0)
                results["jsonl_299s"] = repeated(lambda: long.request(format="jsonl"), max(2, repeat // 2))
            results["throughput_c4_10s"] = throughput(server.url, 10.0, 4, 8 if args.quick else 24)
        finally:
            server.stop()
        if not args.quick:
            server, _ = start_server(args.model_store, Path(tmp) / "memory", env)
            try:
                results["rss_ready_mb"] = peak_rss_mb(server.process.pid)
                Client(server.url, 299.0).request(format="bvh")
                results["peak_rss_299s_mb"] = peak_rss_mb(server.process.pid)
            finally:
                server.stop()
    results["torch_eager_30s"] = torch_eager(args.model_store, results["model"], 30.0, repeat)
    results["encoder_floor"] = {k: v for k, v in floor(args.model_store / results["model"], repeat=repeat).items()
                                if k != "model"}
    args.json.write_text(json.dumps(results, indent=1) + "\n", encoding="utf-8")
    print_table(results)
    print(f"\nwritten to {args.json}")
    return 0


def print_table(r: dict[str, Any]) -> None:
    m = r["machine"]
    print(f"{m['cpu']}, {m['cores']} cores, Python {m['python']}, onnxruntime {m['onnxruntime']}, "
          f"load {m['load_average']}; model {r['model']}; settings {r['settings'] or 'default'}; warm medians of {r['repeat']} runs (cold first in brackets)")
    bvh = r["bvh_30s"]["median_ms"]
    rows = [
        ("30-s utterance → BVH", f"{bvh:.0f} ms ({r['bvh_30s']['cold_ms']:.0f})"),
        ("30-s utterance → JSON", f"{r['json_30s']['median_ms']:.0f} ms"),
        ("first streamed frame (jsonl), 30 s", f"{r['jsonl_30s']['first_frame_median_ms']:.0f} ms "
                                               f"({r['jsonl_30s']['first_frame_cold_ms']:.0f})"),
    ]
    if "jsonl_299s" in r:
        rows.append(("first streamed frame (jsonl), 299 s", f"{r['jsonl_299s']['first_frame_median_ms']:.0f} ms"))
    rows += [
        ("jsonl / sse / jsonl+positions total vs bvh",
         " / ".join(f"{r[k]['median_ms'] / bvh:.2f}×" for k in ("jsonl_30s", "sse_30s", "jsonl_positions_30s"))),
        ("throughput, concurrency 4, 10-s clips", f"{r['throughput_c4_10s']:.0f} s of speech per s"),
    ]
    if "peak_rss_299s_mb" in r:
        rows.append(("peak resident memory, one 299-s request", f"{r['peak_rss_299s_mb']:.0f} MB "
                                                                f"(ready: {r['rss_ready_mb']:.0f} MB)"))
    eager, floor_ = r["torch_eager_30s"], r["encoder_floor"]
    rows += [
        ("start to ready", f"{r['start_to_ready_ms']:.0f} ms"),
        ("ONNX path vs torch eager (generator, 30 s)",
         f"{eager['ratio']:.1f}× ({eager['onnx_ms']:.0f} ms vs {eager['torch_ms']:.0f} ms, {eager['threads']} threads)"),
        ("ONNX path vs torch, per-window nn.GRU", f"{eager['naive_ratio']:.1f}× ({eager['torch_naive_ms']:.0f} ms)"),
        ("speech encoder's float32 floor, 30 s", f"{floor_['floor_30s_ms']:.0f} ms ({floor_['gflop_30s']:.1f} GFLOP at "
                                                 f"{floor_['matmul_gflops']:.0f} GFLOP/s × {floor_['cores']} cores)"),
    ]
    width = max(len(name) for name, _ in rows) + 2
    for name, value in rows:
        print(f"{name:{width}s}{value}")


if __name__ == "__main__":
    raise SystemExit(main())
