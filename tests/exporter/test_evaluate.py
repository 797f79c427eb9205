"""`exporter evaluate` on a demo corpus and on its features folder, with the tiny bundle."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from app.inference import GestureModel
from exporter.__main__ import main
from exporter.errors import ExporterError
from exporter.evaluate import evaluate, format_table
from exporter.synth import synth_corpus
from tests.fixtures.tiny_bundle import build_tiny_bundle


@pytest.fixture(scope="module")
def corpus(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("eval-corpus")
    synth_corpus(root, minutes=0.5, seed=2, clip_seconds=15.0, speech="builtin")
    return root


@pytest.fixture(scope="module")
def bundles(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    store = tmp_path_factory.mktemp("eval-store")
    return [build_tiny_bundle(store, "tiny"), build_tiny_bundle(store, "other", seed=1)]


def test_evaluate_genea_folder_table(corpus: Path, bundles: list[Path]) -> None:
    models = [GestureModel.load(b) for b in bundles]
    table = evaluate(models, corpus, samples=4, segment_seconds=5.0, seed=0)
    assert table["samples"] == 4
    assert set(table) >= {"ground_truth", "model", "mean_pose", "other"}
    for row in ("ground_truth", "mean_pose"):
        assert set(table[row]) == {"speed", "acceleration", "jerk", "rmse", "fgd"}
    for row in ("model", "other"):  # generators also say how far apart two seeds' motions are
        assert set(table[row]) == {"speed", "acceleration", "jerk", "rmse", "fgd", "seeds_apart"}
        assert table[row]["seeds_apart"]["mean"] > 0.0
    assert table["ground_truth"]["rmse"] == {"mean": 0.0, "std": 0.0}
    # FGD: the ground truth against itself is 0; a motionless mean pose is far from it.
    assert table["ground_truth"]["fgd"] == pytest.approx(0.0, abs=1e-6)
    assert table["mean_pose"]["fgd"] > 0.0 and table["model"]["fgd"] > 0.0
    assert table["mean_pose"]["acceleration"]["mean"] == pytest.approx(0.0, abs=1e-9)
    assert table["ground_truth"]["acceleration"]["mean"] > 10.0  # the demo corpus moves
    assert table["model"]["rmse"]["mean"] > 0.0
    assert table["model"] != table["other"]  # two different generators
    assert "ground_truth" in format_table(table)


def test_evaluate_same_seed_same_table(corpus: Path, bundles: list[Path]) -> None:
    model = GestureModel.load(bundles[0])
    first = evaluate([model], corpus, samples=2, segment_seconds=5.0, seed=3)
    assert evaluate([model], corpus, samples=2, segment_seconds=5.0, seed=3) == first


def test_evaluate_command_writes_json_and_records_metrics(corpus: Path, bundles: list[Path], tmp_path: Path,
                                                          capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "metrics.json"
    code = main(["evaluate", str(corpus), "--model", str(bundles[0]), "--samples", "3",
                 "--segment-seconds", "5", "--json", str(out), "--record"])
    assert code == 0
    table = json.loads(out.read_text())
    assert {"ground_truth", "model", "mean_pose"} <= set(table)
    assert "Acc. (cm/s²)" in capsys.readouterr().out
    manifest = json.loads((bundles[0] / "manifest.json").read_text())
    assert manifest["metrics"]["evaluation"] == table
    GestureModel.load(bundles[0])  # recording metrics keeps the bundle valid


def test_evaluate_too_short_data_exits_with_reason(corpus: Path, bundles: list[Path]) -> None:
    with pytest.raises(ExporterError, match="no clip of at least"):
        evaluate([GestureModel.load(bundles[0])], corpus, samples=2, segment_seconds=600.0, seed=0)


def test_evaluate_skips_a_clip_it_cannot_read(corpus: Path, bundles: list[Path], tmp_path: Path,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    import shutil

    copy = tmp_path / "corpus"
    shutil.copytree(corpus, copy)
    broken = sorted((copy / "Transcripts").iterdir())[0]
    broken.write_text('[{"word": "late", "start": 90.0, "end": 91.0}]')  # after the end of its audio
    table = evaluate([GestureModel.load(bundles[0])], copy, samples=10, segment_seconds=5.0, seed=0)
    assert table["samples"] == 3  # the other clip's three segments
    assert f"{broken.stem}: skipped" in capsys.readouterr().err
