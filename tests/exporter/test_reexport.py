"""`exporter reexport`: a bundle's weights read back into torch, its graphs rewritten, everything else kept."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from app.inference import GestureModel
from app.inference.bundle import verify_bundle
from exporter import export
from exporter.errors import ExporterError
from exporter.model import ModelConfig
from exporter.reexport import generator_from_bundle, reexport_bundle
from tests.exporter.test_export import TINY, make_run
from tests.fixtures.tiny_bundle import build_tiny_text_encoder


def _bundle(root: Path, **config: object) -> tuple[Path, torch.nn.Module]:
    generator = make_run(root / "run", ModelConfig(**(TINY | config)))
    build_tiny_text_encoder(root / "store" / "text-encoders" / "tiny-text", dim=8)
    export.export_bundle(root / "run", root / "store" / "tiny-gan")
    return root / "store" / "tiny-gan", generator


@pytest.mark.parametrize("ablation", [{}, {"use_gru": False}, {"use_film": False}, {"use_text": False}])
def test_generator_from_bundle_has_the_trained_weights(tmp_path: Path, ablation: dict) -> None:
    bundle, trained = _bundle(tmp_path, **ablation)
    loaded = generator_from_bundle(bundle)
    for name, value in trained.state_dict().items():
        torch.testing.assert_close(loaded.state_dict()[name], value, rtol=0, atol=0)


def test_reexport_rewrites_graphs_and_keeps_the_manifest(tmp_path: Path) -> None:
    bundle, trained = _bundle(tmp_path)
    before = json.loads((bundle / "manifest.json").read_text())
    before["metrics"] = {"jerk": 1.5}  # what `exporter evaluate` adds must survive
    (bundle / "manifest.json").write_text(json.dumps(before))
    model_before = GestureModel.load(bundle)
    speech = export.parity_inputs(trained.config, 50, seed=3)
    expected = model_before.generate_all(speech, 3)

    parity = reexport_bundle(bundle)

    after = verify_bundle(bundle)  # hashes match the rewritten files
    assert parity <= export.PARITY_TOLERANCE and after["parity"]["max_abs_rad"] == parity
    assert {k: v for k, v in after.items() if k not in ("files", "parity")} == \
        {k: v for k, v in before.items() if k not in ("files", "parity")}
    np.testing.assert_allclose(GestureModel.load(bundle).generate_all(speech, 3), expected, atol=1e-5)
    assert not [p for p in bundle.parent.iterdir() if p.name.endswith(".partial")]


def test_bundle_without_named_weights_is_refused(tmp_path: Path) -> None:
    import onnx

    bundle, _ = _bundle(tmp_path)
    graph = onnx.load(str(bundle / "pose_decoder.onnx"))
    for tensor in graph.graph.initializer:
        tensor.name = "onnx::" + tensor.name  # what constant folding leaves: no parameter names
    for node in graph.graph.node:
        node.input[:] = ["onnx::" + i if i.startswith("generator.") else i for i in node.input]
    onnx.save(graph, str(bundle / "pose_decoder.onnx"))
    manifest = json.loads((bundle / "manifest.json").read_text())
    from app.inference.bundle import sha256_file

    manifest["files"]["pose_decoder.onnx"] = sha256_file(bundle / "pose_decoder.onnx")
    (bundle / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(ExporterError, match="by name"):
        generator_from_bundle(bundle)
