"""`python -m benchmarks` keeps working: a quick run against a real server writes every figure."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


@pytest.mark.slow  # starts a server and runs a few dozen requests: about half a minute
def test_benchmark_quick_run_writes_every_figure(tmp_path: Path) -> None:
    out = tmp_path / "figures.json"
    run = subprocess.run([sys.executable, "-m", "benchmarks", "--quick", "--json", str(out)], cwd=REPO,
                         capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr[-2000:]
    figures = json.loads(out.read_text())
    for key in ("bvh_30s", "json_30s", "jsonl_30s", "sse_30s", "jsonl_positions_30s"):
        assert figures[key]["median_ms"] > 0
    assert figures["jsonl_30s"]["first_frame_median_ms"] < figures["jsonl_30s"]["median_ms"]
    assert figures["throughput_c4_10s"] > 0 and figures["start_to_ready_ms"] > 0
    assert figures["torch_eager_30s"]["ratio"] > 0 and figures["machine"]["cores"] >= 1
    floor = figures["encoder_floor"]
    assert floor["gflop_30s"] > 0 and 0 < floor["floor_30s_ms"] < figures["torch_eager_30s"]["onnx_ms"]
    assert 0.99 < sum(op["share"] for op in floor["ops"].values()) < 1.01 and "MatMul" in floor["ops"]
    assert "30-s utterance → BVH" in run.stdout and "start to ready" in run.stdout


def test_encoder_flop_count_matches_torchs_own_count_of_the_model() -> None:
    """The floor's work figure is the model's real work: torch's FLOP counter over encode_speech agrees."""
    import torch
    from torch.utils.flop_counter import FlopCounterMode

    from benchmarks.encoder_floor import encoder_flops
    from exporter.model import GestureGenerator, ModelConfig

    for config in (ModelConfig(), ModelConfig(text_dim=768, gru_layers=3, gru_hidden=32)):
        generator = GestureGenerator(config).eval()
        frames = 57
        inputs = [torch.zeros(1, frames, width) for width in (config.text_dim, config.audio_dim, config.noise_dim)]
        with torch.no_grad(), FlopCounterMode(display=False) as counter:
            generator.encode_speech(*inputs)
        assert encoder_flops(config.to_dict(), frames) == counter.get_total_flops()


def test_audio_features_benchmark_prints_the_block_and_fft_steps() -> None:
    run = subprocess.run([sys.executable, "-m", "benchmarks.audio_features", "--seconds", "2", "--repeats", "1"],
                         cwd=REPO, capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr[-2000:]
    for step in ("mfcc in 120-row blocks", "numpy rfft, float32, in blocks", "scipy rfft, for comparison"):
        assert step in run.stdout


def test_live_input_benchmark_prints_each_way_of_sending_words() -> None:
    run = subprocess.run([sys.executable, "-m", "benchmarks.live_input", "--seconds", "6"],
                         cwd=REPO, capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr[-2000:]
    lines = [line for line in run.stdout.splitlines() if "ms per second of audio" in line]
    assert len(lines) == 4 and all(line.endswith("120 frames") for line in lines), run.stdout


def test_quantization_benchmark_prints_int8_speed_and_the_error_it_costs() -> None:
    run = subprocess.run([sys.executable, "-m", "benchmarks.quantization", "--repeat", "1"],
                         cwd=REPO, capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr[-2000:]
    assert run.stdout.count("GOP/s") == 3 and "projection alone in int8" in run.stdout, run.stdout
