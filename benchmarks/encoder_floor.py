"""Where the speech encoder's time goes, and the float32 floor under it on this machine.

    python -m benchmarks.encoder_floor [--model model_store/demo] [--frames 100] [--repeat 15]

Runs the bundle's speech encoder over one block on one thread, as each encoder lane of the service
does, under ONNX Runtime's profiler: kernel time by operator type. Counts the block's multiply-adds from
the manifest's model sizes and times ONNX Runtime's MatMul alone, one thread, at the encoder's largest
shape: this core's float32 rate. The work at that rate on every core is the floor: no float32 graph of
this model runs faster here, whatever its layout.
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import onnxruntime as ort
from onnx import TensorProto, helper, numpy_helper

from app.inference.bundle import SPEECH_ENCODER, session_options, verify_bundle

REPO = Path(__file__).resolve().parents[1]
PROJECT_DIM, SPEECH_DIM = 512, 256  # exporter.model's fixed widths (not imported: this needs no torch)


def encoder_flops(model: dict[str, Any], frames: int) -> float:
    """Floating-point operations (2 per multiply-add) of the speech encoder for `frames` frames."""
    window, hidden, layers = model["past"] + model["future"], model["gru_hidden"], model["gru_layers"]
    width = model["text_dim"] * model["use_text"] + model["audio_dim"] * model["use_audio"] + model["noise_dim"]
    gates = 3 * hidden
    per_frame = 2 * width * gates  # layer 0's input projection: once per frame, shared by its windows
    per_window = layers * window * 2 * hidden * gates  # the recurrence, both directions
    per_window += (layers - 1) * window * 2 * (2 * hidden) * gates  # deeper layers' input projections
    per_window += window * 2 * hidden * PROJECT_DIM + PROJECT_DIM * SPEECH_DIM
    return 2.0 * ((frames + window - 1) * per_frame + frames * per_window)


def matmul_gflops(rows: int, inner: int, cols: int, repeat: int) -> float:
    """Best one-thread rate of ONNX Runtime's MatMul (MLAS) for (rows, inner) @ (inner, cols), GFLOP/s."""
    weight = numpy_helper.from_array(np.random.default_rng(0).standard_normal((inner, cols), dtype=np.float32), "w")
    graph = helper.make_graph([helper.make_node("MatMul", ["x", "w"], ["y"])], "matmul",
                              [helper.make_tensor_value_info("x", TensorProto.FLOAT, [rows, inner])],
                              [helper.make_tensor_value_info("y", TensorProto.FLOAT, [rows, cols])], [weight])
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    session = ort.InferenceSession(model.SerializeToString(), session_options(1), providers=["CPUExecutionProvider"])
    feeds = {"x": np.random.default_rng(1).standard_normal((rows, inner), dtype=np.float32)}
    session.run(None, feeds)
    best = min(_seconds(lambda: session.run(None, feeds)) for _ in range(repeat))
    return 2.0 * rows * inner * cols / best / 1e9


def _seconds(step: Any) -> float:
    start = time.perf_counter()
    step()
    return time.perf_counter() - start


def encoder_block(folder: Path, frames: int, repeat: int) -> dict[str, Any]:
    """Median ms of one block on one thread, and each operator type's share of the profiled kernel time."""
    manifest = verify_bundle(folder)
    dims, noise = manifest["features"], manifest["noise_dim"]
    context = frames + manifest["window"]["past"] + manifest["window"]["future"] - 1
    rng = np.random.default_rng(0)
    feeds = {name: rng.standard_normal((1, context, width), dtype=np.float32)
             for name, width in (("text", dims["text_dim"]), ("audio", dims["audio_dim"]), ("noise", noise))}
    session = ort.InferenceSession(str(folder / SPEECH_ENCODER), session_options(1), providers=["CPUExecutionProvider"])
    session.run(None, feeds)
    median_ms = statistics.median(_seconds(lambda: session.run(None, feeds)) for _ in range(repeat)) * 1e3
    with tempfile.TemporaryDirectory() as tmp:
        options = session_options(1)
        options.enable_profiling, options.profile_file_prefix = True, str(Path(tmp) / "encoder")
        profiled = ort.InferenceSession(str(folder / SPEECH_ENCODER), options, providers=["CPUExecutionProvider"])
        for _ in range(3):
            profiled.run(None, feeds)
        events = json.loads(Path(profiled.end_profiling()).read_text())
    kernel: collections.Counter[str] = collections.Counter()
    nodes: collections.Counter[str] = collections.Counter()
    for event in events:
        if event.get("cat") == "Node" and event["name"].endswith("_kernel_time"):
            kernel[event["args"]["op_name"]] += event["dur"]
            nodes[event["args"]["op_name"]] += 1
    total = sum(kernel.values()) or 1
    shares = {op: {"share": time_us / total, "nodes": nodes[op] // 3} for op, time_us in kernel.most_common()}
    return {"frames": frames, "median_ms": median_ms, "gflop": encoder_flops(manifest["model"], frames) / 1e9,
            "ops": shares, "model": manifest["model"]}


def floor(folder: Path, frames: int = 100, repeat: int = 15) -> dict[str, Any]:
    """The block's profile, this core's MatMul rate and the float32 floor of 30 s of speech on all cores."""
    block = encoder_block(folder, frames, repeat)
    model = block["model"]
    inner = (model["past"] + model["future"]) * 2 * model["gru_hidden"]  # the projection's input: 3840
    rate = matmul_gflops(frames, inner, PROJECT_DIM, repeat)
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
    flops_30s = encoder_flops(model, 600) / 1e9
    return {**block, "matmul_gflops": rate, "matmul_shape": [frames, inner, PROJECT_DIM], "cores": cores,
            "gflop_30s": flops_30s,
            "floor_30s_ms": flops_30s / (rate * cores) * 1e3}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", type=Path, default=REPO / "model_store" / "demo")
    parser.add_argument("--frames", type=int, default=100, help="frames of the block (the service's long blocks: 100)")
    parser.add_argument("--repeat", type=int, default=15)
    args = parser.parse_args()
    f = floor(args.model, args.frames, args.repeat)
    print(f"{args.model.name}: {f['frames']}-frame block on one thread, median {f['median_ms']:.1f} ms for "
          f"{f['gflop']:.2f} GFLOP ({f['gflop'] / f['median_ms'] * 1e3:.0f} GFLOP/s); load {os.getloadavg()[0]:.2f}")
    print("kernel time by operator (ONNX Runtime profiler):")
    for op, row in list(f["ops"].items())[:10]:
        print(f"  {op:12s} {row['share'] * 100:5.1f} %  {row['nodes']:4d} nodes")
    rows, inner, cols = f["matmul_shape"]
    print(f"MatMul alone, one thread, {rows}×{inner} @ {inner}×{cols}: {f['matmul_gflops']:.0f} GFLOP/s")
    print(f"floor of 30 s of speech ({f['gflop_30s']:.1f} GFLOP) on {f['cores']} cores at that rate: "
          f"{f['floor_30s_ms']:.0f} ms")


if __name__ == "__main__":
    main()
