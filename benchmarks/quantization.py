"""What int8 would buy the speech encoder here, and what it costs in accuracy.

    python -m benchmarks.quantization [--model model_store/demo] [--repeat 20]

Speed: ONNX Runtime's float32 MatMul against its int8 MatMulInteger (uint8 × int8, which runs on this CPU's
AMX or VNNI units where it has them), one thread, at the encoder's shapes for a 30-s utterance: the 3840→512
projection (the largest), a layer-1 input projection over every window position and one recurrent step.

Accuracy: the bundle's generator in torch with only the projection quantized, in the most accurate int8 form
(inputs per row, weights per output column, both symmetric), rolled out over the export's parity inputs
(600 frames) against the float32 rollout: the largest difference in radians, against the 1e-3 rad that a
quantized export may differ by. The projection is the one step whose error does not pass through the GRU.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np
import onnxruntime as ort
import torch
from onnx import TensorProto, helper, numpy_helper

from app.inference import GestureModel
from exporter.export import PARITY_SEED, parity_inputs, torch_rollout
from exporter.reexport import generator_from_bundle

REPO = Path(__file__).resolve().parents[1]
TOLERANCE = 1e-3  # radians: what the performance issue allows a quantized export


def matmul_ms(m: int, k: int, n: int, integer: bool, repeat: int) -> float:
    """Median ms of one (m, k) @ (k, n) on one thread, float32 MatMul or uint8 × int8 MatMulInteger."""
    rng = np.random.default_rng(0)
    if integer:
        a, b, op, out = rng.integers(0, 255, (m, k), dtype=np.uint8), rng.integers(-127, 127, (k, n), dtype=np.int8), \
            "MatMulInteger", TensorProto.INT32
    else:
        a, b, op, out = rng.standard_normal((m, k), dtype=np.float32), rng.standard_normal((k, n), dtype=np.float32), \
            "MatMul", TensorProto.FLOAT
    kind = TensorProto.UINT8 if integer else TensorProto.FLOAT
    graph = helper.make_graph([helper.make_node(op, ["a", "b"], ["y"])], "g",
                              [helper.make_tensor_value_info("a", kind, [m, k])],
                              [helper.make_tensor_value_info("y", out, [m, n])], [numpy_helper.from_array(b, "b")])
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    options = ort.SessionOptions()
    options.intra_op_num_threads = 1
    session = ort.InferenceSession(model.SerializeToString(), options, providers=["CPUExecutionProvider"])
    session.run(None, {"a": a})
    runs = []
    for _ in range(repeat):
        start = time.perf_counter()
        session.run(None, {"a": a})
        runs.append(time.perf_counter() - start)
    return statistics.median(runs) * 1e3


def int8_rows(x: torch.Tensor) -> torch.Tensor:
    """x rounded to 255 levels per row (the last axis), symmetric about zero: int8's most accurate form."""
    scale = x.abs().amax(-1, keepdim=True).clamp_min(1e-12) / 127
    return torch.round(x / scale).clamp(-127, 127) * scale


def projection_error(folder: Path) -> float:
    """Max |int8-projection rollout - float32 rollout| in radians over the parity inputs."""
    generator = generator_from_bundle(folder)
    model = GestureModel.load(folder)
    speech = parity_inputs(generator.config, 600, PARITY_SEED)
    reference = torch_rollout(generator, speech, PARITY_SEED, model._scale, model._mean)
    project = generator.project
    project.weight.data = int8_rows(project.weight.data)  # per output column of x @ W.T
    project.forward = lambda x: torch.nn.functional.linear(int8_rows(x), project.weight, project.bias)  # type: ignore[method-assign]
    quantized = torch_rollout(generator, speech, PARITY_SEED, model._scale, model._mean)
    return float(np.max(np.abs(quantized - reference)))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", type=Path, default=REPO / "model_store" / "demo")
    parser.add_argument("--repeat", type=int, default=20)
    args = parser.parse_args()
    torch.set_num_threads(1)
    print("one thread; ms per call, float32 MatMul vs uint8 × int8 MatMulInteger")
    for name, (m, k, n) in {"projection 3840→512, 600 frames": (600, 3840, 512),
                            "layer-1 input, 600 windows × 30 positions": (36000, 128, 192),
                            "one recurrent step, 600 windows × 2 directions": (1200, 64, 192)}.items():
        f32, i8 = matmul_ms(m, k, n, False, args.repeat), matmul_ms(m, k, n, True, args.repeat)
        flop = 2 * m * k * n / 1e9
        print(f"{name:48s} float32 {f32:7.3f} ({flop / f32 * 1e3:4.0f} GFLOP/s)   int8 {i8:7.3f} "
              f"({flop / i8 * 1e3:5.0f} GOP/s)   {f32 / i8:4.1f}×")
    error = projection_error(args.model)
    print(f"projection alone in int8 (per row × per column): max {error:.2e} rad from float32 over 600 frames, "
          f"{'within' if error <= TOLERANCE else 'over'} the {TOLERANCE:g} rad allowed")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
