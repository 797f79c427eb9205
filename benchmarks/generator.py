"""Runtime speed of the exported generator: speech encoder once + pose-decoder loop, 30 s of speech.

    python -m benchmarks.generator [--frames 600] [--repeat 7]

Exports randomly initialised generators of the paper's size (text 768) and of our default (text 384)
with `exporter export` (parity check included) into a temporary model store, then times the runtime
(onnxruntime only) with 1 and 2 intra-op threads. Prints min and median of the repeats.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import torch

from app.inference import GestureModel
from exporter import export
from exporter.model import GestureGenerator, ModelConfig
from tests.exporter.test_export import make_run
from benchmarks.timing import timed
from tests.fixtures.tiny_bundle import build_tiny_text_encoder


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--frames", type=int, default=600)
    parser.add_argument("--repeat", type=int, default=7)
    args = parser.parse_args()
    torch.set_num_threads(2)
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        for text_dim in (768, 384):
            config = ModelConfig(text_dim=text_dim)
            make_run(root / f"run{text_dim}", config)
            build_tiny_text_encoder(root / f"store{text_dim}" / "text-encoders" / "tiny-text", dim=text_dim)
            start = time.perf_counter()
            parity = export.export_bundle(root / f"run{text_dim}", root / f"store{text_dim}" / "generator")
            params = sum(p.numel() for p in GestureGenerator(config).parameters())
            print(f"text {text_dim}: {params / 1e6:.2f} M parameters, export {time.perf_counter() - start:.1f} s, parity {parity:.2e} rad")
            for threads in (1, 2):
                model = GestureModel.load(root / f"store{text_dim}" / "generator", threads=threads)
                speech = export.parity_inputs(config, args.frames, seed=0)
                encoded = model.encode(speech, 0)
                enc = timed(lambda: model.encode(speech, 0), args.repeat)
                model.encode = lambda s, seed, e=encoded: e  # type: ignore[method-assign]  # time the loop alone
                loop = timed(lambda: model.generate_all(speech, 0), args.repeat)
                del model.encode
                total = timed(lambda: model.generate_all(speech, 0), args.repeat)
                print(
                    f"  threads {threads}: speech encoder {enc[0]:.0f} ms (median {enc[1]:.0f}), "
                    f"pose loop {loop[0]:.1f} ms (median {loop[1]:.1f}; "
                    f"{loop[0] / args.frames * 1e3:.0f} µs/frame), total {total[0]:.0f} ms for {args.frames} frames"
                )


if __name__ == "__main__":
    main()
