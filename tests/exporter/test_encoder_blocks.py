"""The chunked speech encoder gives exactly the whole-utterance speech code, whichever way a graph takes
its context: the default bundle's real windowed encoder, and graphs that pad their edges themselves."""

from __future__ import annotations

import json
import threading
import time
import warnings
from pathlib import Path

import numpy as np
import pytest
import torch

from app.inference import GestureModel
from app.inference.bundle import SPEECH_ENCODER, sha256_file
from app.inference.generator import noise_for
from app.settings import DEFAULT_MODEL_STORE
from exporter import export
from exporter.model import GestureGenerator, ModelConfig
from exporter.reexport import generator_from_bundle
from tests.exporter.test_export import TINY, make_run
from tests.fixtures.tiny_bundle import build_tiny_text_encoder


def torch_code(generator: GestureGenerator, speech: export.SpeechFeatures, seed: int) -> np.ndarray:
    """The reference: the whole utterance through torch, the graph's edges padded by encode_speech."""
    c = generator.config
    noise = torch.from_numpy(noise_for(seed, speech.frames, c.noise_dim, c.noise_correlation))[None]
    with torch.no_grad():
        return generator.encode_speech(torch.from_numpy(np.asarray(speech.text))[None],
                                       torch.from_numpy(speech.audio)[None], noise)[0].numpy()


@pytest.fixture(scope="module")
def demo() -> tuple[GestureModel, GestureGenerator]:
    folder = DEFAULT_MODEL_STORE / "demo"
    return GestureModel.load(folder), generator_from_bundle(folder)


@pytest.mark.parametrize(("frames", "first", "size"), [(517, 20, 200), (517, 7, 50), (90, 1, 1), (25, 20, 200)])
def test_default_bundle_blocks_equal_the_whole_utterance(demo: tuple[GestureModel, GestureGenerator],
                                                         frames: int, first: int, size: int) -> None:
    model, generator = demo
    assert model.edges == "runtime"
    speech = export.parity_inputs(generator.config, frames, seed=4)
    blocks = list(model.encode_blocks(speech, seed=2, first=first, size=size))
    assert len(blocks[0]) == min(first, frames) and all(len(b) <= size for b in blocks[1:])
    np.testing.assert_allclose(np.concatenate(blocks), torch_code(generator, speech, 2), atol=1e-5, rtol=0)


class _PaddingGraph(torch.nn.Module):
    """A speech encoder that pads its own edges (what bundles without window.edges hold)."""

    def __init__(self, generator: GestureGenerator) -> None:
        super().__init__()
        self.generator = generator

    def forward(self, text: torch.Tensor, audio: torch.Tensor, noise: torch.Tensor) -> torch.Tensor:
        return self.generator.encode_speech(text, audio, noise)


def test_graph_that_pads_its_edges_gives_the_same_blocks(tmp_path: Path) -> None:
    config = ModelConfig(**(TINY | {"past": 4, "future": 6}))
    generator = make_run(tmp_path / "run", config)
    build_tiny_text_encoder(tmp_path / "store" / "text-encoders" / "tiny-text", dim=8)
    bundle = tmp_path / "store" / "padding"
    export.export_bundle(tmp_path / "run", bundle)
    args = tuple(torch.zeros(1, 12, d) for d in (config.text_dim, config.audio_dim, config.noise_dim))
    with warnings.catch_warnings(), torch.no_grad():
        warnings.simplefilter("ignore")
        torch.onnx.export(_PaddingGraph(generator).eval(), args, str(bundle / SPEECH_ENCODER), dynamo=False,
                          opset_version=export.OPSET, input_names=["text", "audio", "noise"], output_names=["speech"],
                          dynamic_axes={n: {1: "frames"} for n in ("text", "audio", "noise", "speech")})
    manifest = json.loads((bundle / "manifest.json").read_text())
    del manifest["window"]["edges"]  # as bundles exported before the field existed
    manifest["files"][SPEECH_ENCODER] = sha256_file(bundle / SPEECH_ENCODER)
    (bundle / "manifest.json").write_text(json.dumps(manifest))
    model = GestureModel.load(bundle)
    assert model.edges == "graph"
    speech = export.parity_inputs(config, 83, seed=5)
    expected = torch_code(generator, speech, 1)
    for first, size in ((20, 200), (3, 10), (1, 1)):
        blocks = np.concatenate(list(model.encode_blocks(speech, seed=1, first=first, size=size)))
        np.testing.assert_allclose(blocks, expected, atol=1e-5, rtol=0)


def test_alone_blocks_use_every_thread_and_give_identical_results() -> None:
    """Blocks encoded side by side (a request alone) and one after another (requests overlapping) agree
    bit for bit, the caller is asked before each block it may hand to a lane, and the lanes are used."""
    model = GestureModel.load(DEFAULT_MODEL_STORE / "demo", threads=2)
    speech = export.parity_inputs(ModelConfig.from_dict(dict(model.manifest["model"])), 450, seed=8)
    asked: list[bool] = []

    def alternating() -> bool:
        asked.append(len(asked) % 2 == 0)
        return asked[-1]

    lanes: set[str] = set()
    run = model._run_encoder

    def recorded(*args):  # noqa: ANN002, ANN202 - the wrapped method's signature
        lanes.add(threading.current_thread().name)
        return run(*args)

    model._run_encoder = recorded  # type: ignore[method-assign]
    mixed = np.concatenate(list(model.encode_blocks(speech, seed=3, alone=alternating)))
    assert True in asked and False in asked
    lanes.clear()
    narrow = np.concatenate(list(model.encode_blocks(speech, seed=3, alone=lambda: False)))
    assert lanes == {threading.current_thread().name}  # requests overlapping: every block on the caller's thread
    lanes.clear()
    wide = np.concatenate(list(model.encode_blocks(speech, seed=3, alone=lambda: True)))
    assert lanes and all(name.startswith("encoder") for name in lanes)  # alone: the blocks ran on the lanes
    assert np.array_equal(mixed, narrow) and np.array_equal(wide, narrow)


def test_lanes_pass_on_a_failure_stop_with_their_consumer_and_are_absent_at_one_thread() -> None:
    model = GestureModel.load(DEFAULT_MODEL_STORE / "demo", threads=2)
    speech = export.parity_inputs(ModelConfig.from_dict(dict(model.manifest["model"])), 450, seed=8)
    run, calls = model._run_encoder, []

    def failing(*args):  # noqa: ANN002, ANN202 - the wrapped method's signature
        calls.append(threading.current_thread().name)
        if len(calls) == 3:
            raise RuntimeError("lane failed")
        return run(*args)

    model._run_encoder = failing  # type: ignore[method-assign]
    with pytest.raises(RuntimeError, match="lane failed"):
        list(model.encode_blocks(speech, seed=3))
    calls.clear()
    blocks = model.encode_blocks(speech, seed=3)
    next(blocks)
    blocks.close()  # the consumer went away after the first block
    time.sleep(0.5)
    assert len(calls) <= 1 + model.lanes  # the first block and at most the ones already handed to the lanes
    model._run_encoder = run  # type: ignore[method-assign]
    assert len(list(model.encode_blocks(speech, seed=3))) == 6  # still serving after a failure
    assert GestureModel.load(DEFAULT_MODEL_STORE / "demo", threads=1)._lane_pool is None
