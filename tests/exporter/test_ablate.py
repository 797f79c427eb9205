"""`exporter ablate`: variants trained alike from one config, exported, evaluated together, table written."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from exporter.__main__ import main
from exporter.ablate import VARIANTS, variant_config
from exporter.dataset import build_dataset
from exporter.model import ModelConfig
from exporter.synth import synth_corpus
from exporter.train import TrainConfig
from tests.fixtures.tiny_bundle import build_tiny_text_encoder


def test_variant_configs_change_one_setting_each() -> None:
    base = TrainConfig(model=ModelConfig(text_dim=8, gru_hidden=8))
    for name, change in VARIANTS.items():
        config = variant_config(base, change).model
        differs = {k for k, v in config.to_dict().items() if v != base.model.to_dict()[k]}
        assert differs <= set(change) | {"audio_dim"}, name
        assert config.audio_dim == ModelConfig.for_audio(config.audio_kind).audio_dim
    assert variant_config(base, {}).model == base.model


@pytest.mark.slow  # trains and exports three tiny variants: about half a minute
def test_ablate_command_trains_exports_and_tabulates(tmp_path: Path) -> None:
    synth_corpus(tmp_path / "corpus", minutes=1.0, seed=4, clip_seconds=10.0, speech="builtin")
    encoder = tmp_path / "encoders" / "tiny-text"
    build_tiny_text_encoder(encoder, dim=8)
    build_dataset(tmp_path / "corpus", tmp_path / "features", encoder, seed=0, progress=False)
    config = {"epochs": 1, "batch_size": 4, "max_batches": 2, "val_max_clips": 1, "device": "cpu",
              "model": {"text_dim": 8, "gru_hidden": 8, "past": 4, "future": 6}}
    (tmp_path / "base.json").write_text(json.dumps(config))
    out = tmp_path / "ablations"
    code = main(["ablate", str(tmp_path / "features"), "--out", str(out), "--config", str(tmp_path / "base.json"),
                 "--variants", "full,no-text,prosody", "--samples", "4", "--segment-seconds", "3"])
    assert code == 0
    table = json.loads((out / "ablations.json").read_text())
    assert {"ground_truth", "full", "no-text", "prosody", "mean_pose"} <= set(table)
    assert all("fgd" in table[row] for row in ("full", "no-text", "prosody"))
    manifests = {n: json.loads((out / "store" / n / "manifest.json").read_text()) for n in ("full", "no-text", "prosody")}
    assert manifests["no-text"]["features"]["use_text"] is False
    assert manifests["prosody"]["features"]["audio_kind"] == "prosody"
    assert (out / "store" / "text-encoders" / "tiny-text" / "model.onnx").is_file()  # copied from the run's encoder
    markdown = (out / "ablations.md").read_text()
    assert markdown.count("\n| ") == 6 and "| prosody |" in markdown  # the rule and five rows
    assert main(["ablate", str(tmp_path / "features"), "--out", str(out), "--variants", "bogus"]) == 2


@pytest.mark.parametrize(("variants", "said"), [(",,", "--variants: no variant named"),
                                                ("full,nope", "--variants: unknown variants nope")])
def test_ablate_variants_that_name_nothing_are_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                        variants: str, said: str) -> None:
    assert main(["ablate", str(tmp_path), "--out", str(tmp_path / "a"), "--variants", variants]) == 2
    assert said in capsys.readouterr().err
