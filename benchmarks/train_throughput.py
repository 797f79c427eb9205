"""Training throughput, naive (nn.GRU per window) vs shared layer-0 projection: prints frames per second.

    python -m benchmarks.train_throughput [--batch 16] [--steps 3] [--text-dim 384]

Synthetic normalised batches of the paper's segment length; one step = one D and one G update.
The two encoders are timed alternately so machine load hits both alike.
"""

from __future__ import annotations

import argparse
import time

import torch

from exporter.model import GestureDiscriminator, GestureGenerator, ModelConfig
from exporter.train import TrainConfig, train_step
from exporter.training_data import Batch


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch", type=int, default=16)
    parser.add_argument("--frames", type=int, default=64)
    parser.add_argument("--steps", type=int, default=3)
    parser.add_argument("--text-dim", type=int, default=384)
    args = parser.parse_args()
    mc = ModelConfig(text_dim=args.text_dim)
    torch.manual_seed(0)
    gen, disc = GestureGenerator(mc), GestureDiscriminator(mc)
    opt_g, opt_d = (torch.optim.Adam(m.parameters(), lr=1e-4) for m in (gen, disc))
    n = args.frames + mc.window - 1
    batch = Batch(torch.randn(args.batch, n, mc.text_dim), torch.randn(args.batch, n, mc.audio_dim),
                  torch.zeros(args.batch, 135), torch.rand(args.batch, args.frames, 45) - 0.5, torch.ones(args.batch, n, 1))
    times: dict[str, float] = {"naive": 0.0, "shared": 0.0}
    for encoder in times:  # warm-up (allocator, oneDNN primitives)
        train_step(gen, disc, opt_g, opt_d, batch, TrainConfig(encoder=encoder), 0.5)
    for _ in range(args.steps):
        for encoder in times:
            began = time.perf_counter()
            train_step(gen, disc, opt_g, opt_d, batch, TrainConfig(encoder=encoder), 0.5)
            times[encoder] += time.perf_counter() - began
    frames = args.steps * args.batch * args.frames
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, batch {args.batch} x {args.frames} frames, "
          f"text dim {mc.text_dim}")
    for encoder, seconds in times.items():
        print(f"{encoder:>6}: {frames / seconds:8.0f} frames/s  ({seconds / args.steps:.3f} s/step)")


if __name__ == "__main__":
    main()
