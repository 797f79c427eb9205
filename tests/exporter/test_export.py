"""Export: a tiny randomly initialised GestureGenerator → bundle, with the torch-vs-ONNX parity check."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import pytest
import torch

from app.inference import GestureModel
from app.motion.joints import UPPER_BODY_JOINTS
from exporter import export
from exporter.errors import ExporterError
from exporter.model import GestureGenerator, ModelConfig
from exporter.train import TrainConfig, write_run_files
from tests.fixtures.tiny_bundle import _skeleton_bvh, build_tiny_text_encoder

pytestmark = pytest.mark.slow  # exports real (tiny) torch models: a few seconds

TINY = dict(text_dim=8, past=2, future=3, gru_hidden=8, gru_layers=2)


def make_run(folder: Path, config: ModelConfig, seed: int = 0) -> GestureGenerator:
    """A run folder as `exporter train` leaves it (its own write_run_files), around a random generator."""
    torch.manual_seed(seed)
    generator = GestureGenerator(config).eval()
    rng = np.random.default_rng(seed)
    mean = rng.normal(0, 0.2, 45)
    stats = {
        "text": {"mean": [0.0] * config.text_dim, "std": [1.0] * config.text_dim},
        "mfcc": {"mean": rng.normal(0, 5, 26).tolist(), "std": rng.uniform(5, 20, 26).tolist()},
        "motion": {"mean": mean.tolist(), "std": [0.3] * 45, "scale": rng.uniform(0.5, 1.5, 45).tolist()},
    }
    dataset = {
        "fps": 20, "text_encoder": {"id": "tiny-text", "dim": config.text_dim}, "joints": list(UPPER_BODY_JOINTS),
        "splits": {"train": ["a"], "validation": [], "test": []}, "split_seconds": {"train": 60.0},
        "stats": stats, "mean_pose": mean.tolist(),
    }
    features = folder.parent / f"{folder.name}-features"
    features.mkdir(parents=True)
    _skeleton_bvh(features / "skeleton.bvh")
    train_config = TrainConfig(epochs=1, model=config)
    write_run_files(folder, features, dataset, train_config)
    (folder / "checkpoints").mkdir()
    state = {"epoch": 1, "generator": generator.state_dict(), "model_config": config.to_dict(),
             "train_config": train_config.to_dict(), "log": [{"epoch": 1, "val_mse": 0.5}]}
    torch.save(state, folder / "checkpoints" / "last.pt")
    return generator


def _export_args(run: Path, out: Path) -> argparse.Namespace:
    """`exporter export RUN --out OUT --version 1` as its own parser reads it."""
    parser = argparse.ArgumentParser()
    export.add_arguments(parser)
    return parser.parse_args([str(run), "--out", str(out), "--version", "1"])


@pytest.fixture(scope="module")
def exported(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, GestureGenerator, float]:
    root = tmp_path_factory.mktemp("export")
    generator = make_run(root / "run", ModelConfig(**TINY))
    build_tiny_text_encoder(root / "store" / "text-encoders" / "tiny-text", dim=8)
    parity = export.export_bundle(root / "run", root / "store" / "tiny-gan", version="0.1.0")
    return root / "store" / "tiny-gan", generator, parity


def test_export_bundle_passes_parity(exported: tuple[Path, GestureGenerator, float]) -> None:
    bundle, _, parity = exported
    assert parity <= export.PARITY_TOLERANCE
    manifest = json.loads((bundle / "manifest.json").read_text())
    assert manifest["parity"]["max_abs_rad"] == parity and manifest["parity"]["frames"] == 600
    assert manifest["window"] == {"past": 2, "future": 3, "edges": "runtime"} and manifest["version"] == "0.1.0"
    assert manifest["text_encoder"]["path"] == "../text-encoders/tiny-text"
    assert set(manifest["files"]) == {"speech_encoder.onnx", "pose_decoder.onnx", "pose_rollout.onnx", "skeleton.bvh"}
    assert not [p for p in bundle.parent.iterdir() if p.name.endswith(".partial")]  # staging cleaned up


def test_export_bundle_runtime_equals_torch_rollout(exported: tuple[Path, GestureGenerator, float]) -> None:
    bundle, generator, _ = exported
    model = GestureModel.load(bundle, threads=2)
    speech = export.parity_inputs(generator.config, 100, seed=9)
    expected = export.torch_rollout(generator, speech, 9, model._scale, model._mean)
    np.testing.assert_allclose(model.generate_all(speech, 9), expected, atol=1e-4)
    # The speech encoder graph keeps a dynamic frame axis: a different length works too.
    assert model.generate_all(export.parity_inputs(generator.config, 7, seed=1), 1).shape == (7, 45)


def test_export_command_broken_parity_exits_nonzero_and_writes_nothing(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    make_run(tmp_path / "run", ModelConfig(**{**TINY, "use_gru": False}))
    build_tiny_text_encoder(tmp_path / "store" / "text-encoders" / "tiny-text", dim=8)
    real = export.torch_rollout
    monkeypatch.setattr(export, "torch_rollout", lambda *a, **k: real(*a, **k) + 1e-3)
    out = tmp_path / "store" / "broken"
    assert export.run(_export_args(tmp_path / "run", out)) != 0
    assert "parity check failed" in capsys.readouterr().err
    assert sorted(p.name for p in (tmp_path / "store").iterdir()) == ["text-encoders"]


def test_export_command_missing_text_encoder_fails(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    make_run(tmp_path / "run", ModelConfig(**TINY))
    assert export.run(_export_args(tmp_path / "run", tmp_path / "store" / "m")) == 1
    assert "exporter text-encoder" in capsys.readouterr().err
    assert not (tmp_path / "store" / "m").exists()


@pytest.mark.parametrize(
    "ablation",
    [{"use_text": False}, {"use_audio": False}, {"use_gru": False}, {"use_film": False},
     {"audio_kind": "mel+prosody", "audio_dim": 66}],
    ids=["no-text", "no-audio", "no-gru", "no-film", "mel+prosody"],
)
def test_export_every_ablation_gives_a_servable_bundle(tmp_path: Path, ablation: dict) -> None:
    config = ModelConfig(**(TINY | ablation))
    generator = make_run(tmp_path / "run", config)
    if config.audio_kind != "mfcc":  # the run's statistics must cover the parts of the audio kind
        stats_path = tmp_path / "run" / "stats.json"
        stats = json.loads(stats_path.read_text())
        stats["stats"] |= {"mel": {"mean": [0.0] * 64, "std": [1.0] * 64}, "prosody": {"mean": [0.0] * 2, "std": [1.0] * 2}}
        stats["audio_kind"] = config.audio_kind
        stats_path.write_text(json.dumps(stats))
    build_tiny_text_encoder(tmp_path / "store" / "text-encoders" / "tiny-text", dim=8)
    parity = export.export_bundle(tmp_path / "run", tmp_path / "store" / "ablated")
    assert parity <= 1e-4
    model = GestureModel.load(tmp_path / "store" / "ablated")
    speech = export.parity_inputs(config, 40, seed=1)
    frames = model.generate_all(speech, seed=2)
    expected = export.torch_rollout(generator, speech, 2, model._scale, model._mean)
    assert frames.shape == (40, 45) and np.abs(frames - expected).max() <= 1e-4


def test_export_bundle_is_readable_by_other_users(exported: tuple[Path, GestureGenerator, float]) -> None:
    """The container runs the service as its own user: the bundle folder must not stay mkdtemp-private."""
    bundle, _, _ = exported
    assert bundle.stat().st_mode & 0o005 == 0o005  # others may list and enter it
    assert all(f.stat().st_mode & 0o004 for f in bundle.iterdir())


def test_export_into_a_fresh_store_copies_the_runs_text_encoder(tmp_path: Path) -> None:
    """Bring your own data: the store has no text encoder yet; export copies the one the features used."""
    from app.inference.bundle import TEXT_ENCODER_FILES, hash_files

    make_run(tmp_path / "run", ModelConfig(**TINY))
    used = tmp_path / "elsewhere" / "tiny-text"
    build_tiny_text_encoder(used, dim=8)
    stats_path = tmp_path / "run" / "stats.json"
    stats = json.loads(stats_path.read_text())
    stats["text_encoder"] |= {"folder": str(used), "files": hash_files(used, TEXT_ENCODER_FILES)}
    stats_path.write_text(json.dumps(stats))
    store = tmp_path / "fresh-store"
    export.export_bundle(tmp_path / "run", store / "mine")
    assert hash_files(store / "text-encoders" / "tiny-text", TEXT_ENCODER_FILES) == stats["text_encoder"]["files"]
    assert GestureModel.load(store / "mine").text_encoder is not None  # the bundle serves from the new store
    (used / "encoder.json").write_text((used / "encoder.json").read_text() + " ")  # the source changed since
    with pytest.raises(export.ExporterError, match="changed since"):
        export.export_bundle(tmp_path / "run", tmp_path / "other-store" / "mine")


def test_export_with_smoothing_records_it_and_checks_parity_on_what_is_sent(tmp_path: Path) -> None:
    make_run(tmp_path / "run", ModelConfig(**TINY))
    build_tiny_text_encoder(tmp_path / "store" / "text-encoders" / "tiny-text", dim=8)
    parity = export.export_bundle(tmp_path / "run", tmp_path / "store" / "smooth", smoothing=0.75)
    manifest = json.loads((tmp_path / "store" / "smooth" / "manifest.json").read_text())
    assert manifest["smoothing_sigma"] == 0.75 and manifest["noise_correlation"] == 0.9
    assert parity <= export.PARITY_TOLERANCE
    assert GestureModel.load(tmp_path / "store" / "smooth").smoothing == 0.75


def test_export_can_average_the_weights_of_several_epochs(tmp_path: Path) -> None:
    config = ModelConfig(**TINY)
    make_run(tmp_path / "run", config)
    checkpoints = tmp_path / "run" / "checkpoints"
    generators = []
    for epoch, seed in ((1, 11), (2, 12)):
        torch.manual_seed(seed)
        generators.append(GestureGenerator(config).eval())
        torch.save({"epoch": epoch, "generator": generators[-1].state_dict()}, checkpoints / f"epoch_{epoch:03d}.pt")
    build_tiny_text_encoder(tmp_path / "store" / "text-encoders" / "tiny-text", dim=8)
    parity = export.export_bundle(tmp_path / "run", tmp_path / "store" / "mean", average=(1, 2))
    assert parity <= export.PARITY_TOLERANCE  # checked against the averaged generator
    from exporter.reexport import generator_from_bundle

    weights = generator_from_bundle(tmp_path / "store" / "mean").state_dict()
    for name in ("project.weight", "gru.weight_hh_l1", "out.bias"):
        expected = (generators[0].state_dict()[name] + generators[1].state_dict()[name]) / 2
        torch.testing.assert_close(weights[name], expected)
    manifest = json.loads((tmp_path / "store" / "mean" / "manifest.json").read_text())
    assert manifest["training"]["averaged_epochs"] == [1, 2]
    with pytest.raises(export.ExporterError, match="epoch_003.pt not in"):
        export.export_bundle(tmp_path / "run", tmp_path / "store" / "more", average=(1, 3))
    assert export.epoch_range("18-22") == (18, 22) and export.epoch_range("7") == (7, 7)
    with pytest.raises(argparse.ArgumentTypeError):
        export.epoch_range("last")


def test_export_force_replaces_only_a_bundle(exported: tuple[Path, GestureGenerator, float], tmp_path: Path) -> None:
    """--force once deleted whatever --out named: a whole model store, or its shared text encoders."""
    bundle, _, _ = exported
    store = bundle.parent
    run = bundle.parent.parent / "run"
    for out, what in ((store, "is a model store"), (store / "text-encoders", "the store's shared text encoders")):
        with pytest.raises(ExporterError, match=f"{what}.*--force replaces only a bundle"):
            export.export_bundle(run, out, force=True)
    (tmp_path / "notes").mkdir()
    (tmp_path / "notes" / "todo.txt").write_text("mine")
    with pytest.raises(ExporterError, match="is a folder that is no bundle"):
        export.export_bundle(run, tmp_path / "notes", force=True)
    assert (tmp_path / "notes" / "todo.txt").read_text() == "mine" and (store / "text-encoders").is_dir()
    with pytest.raises(ExporterError, match="--smoothing-sigma -1 is not a σ in frames from 0 to 5"):
        export.export_bundle(run, tmp_path / "new", smoothing=-1.0)
    for name, version in (("my model/../x", "1"), ("ok", "")):
        with pytest.raises(ExporterError, match="is not a name the service can report"):
            export.export_bundle(run, tmp_path / "new", name=name, version=version)
    assert not (tmp_path / "new").exists()
