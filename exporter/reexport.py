"""`python -m exporter reexport BUNDLE`: rewrite a bundle's graphs with this exporter, from its own weights.

A bundle carries its trained weights as the ONNX graphs' initializers, so a newer, faster graph layout
can be given to an existing model without its training run: the weights are read back into a
:class:`GestureGenerator`, the graphs exported again, the parity check run against the new graphs and the
manifest's hashes and parity updated. Everything else in the manifest (statistics, training, metrics)
is kept. The torch-eager benchmark uses :func:`generator_from_bundle` too.
"""

from __future__ import annotations

import argparse
import json
import shutil
import tempfile
from pathlib import Path

import numpy as np
import onnx
import torch
from onnx import numpy_helper

from app.inference.bundle import (
    BUNDLE_FILES, MANIFEST, POSE_DECODER, SPEECH_ENCODER, hash_files, verify_bundle, write_manifest,
)
from app.inference.generator import GestureModel, noise_for
from exporter.errors import ExporterError
from exporter.export import (
    GRAPH_EDGES, GRAPH_FILES, PARITY_FRAMES, PARITY_TOLERANCE, check_parity, export_graphs, parity_inputs,
)
from exporter.model import GestureGenerator, ModelConfig

PREFIX = "generator."  # the graph wrappers hold the generator under this name
CHECK_FRAMES = 64  # frames of random speech on which the loaded weights must reproduce the bundle
CHECK_TOLERANCE = 1e-4


def _initializers(path: Path) -> dict[str, np.ndarray]:
    """The graph's weights by parameter name (the exporter keeps the names: no constant folding)."""
    graph = onnx.load(str(path)).graph
    return {t.name[len(PREFIX):]: numpy_helper.to_array(t) for t in graph.initializer if t.name.startswith(PREFIX)}


def generator_from_bundle(folder: Path) -> GestureGenerator:
    """The bundle's generator in torch (eval mode), checked to reproduce the bundle's speech encoder."""
    folder = Path(folder)
    manifest = verify_bundle(folder)
    if "model" not in manifest:
        raise ExporterError(f"{folder / MANIFEST} has no 'model' configuration; it cannot be rebuilt in torch.")
    config = dict(manifest["model"]) | {"noise_correlation": manifest.get("noise_correlation", 0.0)}
    generator = GestureGenerator(ModelConfig.from_dict(config)).eval()
    expected = generator.state_dict()
    state: dict[str, np.ndarray] = {}
    for graph in (SPEECH_ENCODER, POSE_DECODER):
        state |= {k: v for k, v in _initializers(folder / graph).items() if k in expected}
    absent = sorted(set(expected) - set(state))
    wrong = sorted(k for k in state if tuple(state[k].shape) != tuple(expected[k].shape))
    if absent or wrong:
        raise ExporterError(f"{folder}: the graphs do not hold the generator's weights by name (missing {absent}, "
                            f"wrong shape {wrong}); bundles exported with constant folding cannot be rebuilt.")
    generator.load_state_dict({k: torch.from_numpy(np.array(v)) for k, v in state.items()})
    _check_encoder(generator, GestureModel.load(folder), folder)
    return generator


def _check_encoder(generator: GestureGenerator, model: GestureModel, folder: Path) -> None:
    """The weights read back must give the bundle's own speech code (catches a wrong weight order)."""
    speech = parity_inputs(generator.config, CHECK_FRAMES, seed=0)
    onnx_code = model.encode(speech, seed=0)
    c = generator.config
    noise = torch.from_numpy(noise_for(0, CHECK_FRAMES, c.noise_dim, c.noise_correlation))[None]
    with torch.no_grad():
        torch_code = generator.encode_speech(torch.from_numpy(speech.text)[None], torch.from_numpy(speech.audio)[None],
                                             noise)[0].numpy()
    gap = float(np.max(np.abs(torch_code - onnx_code)))
    if not gap <= CHECK_TOLERANCE:
        raise ExporterError(f"{folder}: weights read from the graphs differ from the bundle by {gap:.2e}.")


def reexport_bundle(folder: Path) -> float:
    """Replace the bundle's graphs with freshly exported ones; returns the new parity figure."""
    folder = Path(folder)
    generator = generator_from_bundle(folder)
    manifest = json.loads((folder / MANIFEST).read_text(encoding="utf-8"))
    staging = Path(tempfile.mkdtemp(prefix=f".{folder.name}.", suffix=".partial", dir=folder.parent))
    try:
        for name in BUNDLE_FILES:
            shutil.copy2(folder / name, staging / name)
        export_graphs(generator, staging)
        manifest["window"]["edges"] = GRAPH_EDGES  # how the new speech encoder takes its context
        manifest["files"] = hash_files(staging, GRAPH_FILES)
        write_manifest(staging, manifest)
        parity = check_parity(generator, staging)
        if not parity <= PARITY_TOLERANCE:
            raise ExporterError(f"parity check failed: {parity:.3e} rad > {PARITY_TOLERANCE:g}; bundle unchanged.")
        manifest["parity"] = {"max_abs_rad": parity, "frames": PARITY_FRAMES, "tolerance": PARITY_TOLERANCE}
        write_manifest(staging, manifest)
        for name in (*GRAPH_FILES, MANIFEST):  # each file replaced atomically; the manifest last
            (staging / name).replace(folder / name)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return parity


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("bundle", type=Path, help="bundle folder, e.g. model_store/demo")


def run(args: argparse.Namespace) -> int:
    parity = reexport_bundle(args.bundle)
    print(f"re-exported {args.bundle}: parity {parity:.3e} rad over {PARITY_FRAMES} frames")
    return 0
