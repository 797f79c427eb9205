"""exporter.train: run folder contents, log columns, reproducibility, exact resume, learning."""

from __future__ import annotations

import argparse
import csv
import json
import re
from pathlib import Path

import numpy as np
import pytest
import torch

from exporter import train as train_module
from exporter.errors import ExporterError
from exporter.model import ModelConfig
from exporter.train import LOG_COLUMNS, TrainConfig, feedback_probability, load_checkpoint, train

TEXT_DIM = 8
STREAM_DIMS = {"mfcc": 26, "mel": 64, "prosody": 2, "motion": 45}


def make_features(root: Path, clips: int = 3, frames: int = 60, seed: int = 0, learnable: bool = False) -> Path:
    """A random FEATURES folder in the `exporter dataset` layout (raw streams + dataset.json statistics).

    learnable: the pose is a fixed smooth function of the MFCCs, so a generator can fit it.
    """
    rng = np.random.default_rng(seed)
    (root / "clips").mkdir(parents=True)
    stems = [f"clip{i}" for i in range(clips)]
    data = {}
    for stem in stems:
        streams = {"text": rng.standard_normal((frames, TEXT_DIM))}
        streams |= {k: rng.standard_normal((frames, d)) for k, d in STREAM_DIMS.items()}
        if learnable:
            streams["mfcc"] = np.repeat(rng.standard_normal((frames // 10 + 1, 26)), 10, axis=0)[:frames]
            streams["motion"] = np.tanh(streams["mfcc"][:, :45 % 26 + 1].mean(axis=1, keepdims=True)) * np.ones(45)
        data[stem] = {k: v.astype(np.float32) for k, v in streams.items()}
        np.savez(root / "clips" / f"{stem}.npz", **data[stem])
    stats = {}
    for k in ("text", *STREAM_DIMS):
        allv = np.concatenate([data[s][k] for s in stems])
        stats[k] = {"mean": allv.mean(0).tolist(), "std": (allv.std(0) + 1e-6).tolist()}
    stats["motion"]["scale"] = (np.abs(allv - allv.mean(0)).max(0) * 1.1 + 1e-3).tolist()
    splits = {"train": stems[:-1], "validation": stems[-1:], "test": []}
    doc = {
        "fps": 20, "text_encoder": {"id": "random", "dim": TEXT_DIM}, "joints": [f"J{i}" for i in range(15)],
        "splits": splits, "stats": stats, "mean_pose": stats["motion"]["mean"],
        "clips": {s: {"frames": frames, "duration": frames / 20, "split": "train"} for s in stems}, "skipped": [],
    }
    (root / "dataset.json").write_text(json.dumps(doc))
    (root / "skeleton.bvh").write_text("HIERARCHY\n")
    return root


def tiny_config(**overrides: object) -> TrainConfig:
    base = {
        "epochs": 2, "batch_size": 2, "segment_frames": 40, "segment_hop": 10, "max_batches": 1,
        "feedback_ramp_epochs": 2, "device": "cpu", "model": ModelConfig(text_dim=TEXT_DIM, gru_hidden=8),
    }
    return TrainConfig(**{**base, **overrides})


@pytest.fixture()
def features(tmp_path: Path) -> Path:
    return make_features(tmp_path / "features")


def read_log(run: Path) -> list[dict[str, str]]:
    with (run / "log.csv").open(newline="") as f:
        return list(csv.DictReader(f))


def test_train_writes_checkpoints_log_and_run_files(features: Path, tmp_path: Path) -> None:
    run = tmp_path / "run"
    rows = train(features, run, tiny_config())
    assert len(rows) == 2
    assert {p.name for p in (run / "checkpoints").iterdir()} == {"epoch_001.pt", "epoch_002.pt", "last.pt"}
    log = read_log(run)
    assert tuple(log[0]) == LOG_COLUMNS and [r["epoch"] for r in log] == ["1", "2"]
    assert all(r[c] != "" for r in log for c in LOG_COLUMNS), "every loss and validation column is filled"
    state = load_checkpoint(run / "checkpoints" / "last.pt")
    assert state["epoch"] == 2 and state["model_config"]["text_dim"] == TEXT_DIM
    assert set(state) >= {"generator", "discriminator", "optimizer_g", "optimizer_d", "train_config", "model_config"}
    config = json.loads((run / "config.json").read_text())
    assert TrainConfig.from_dict(config["train"]).model.text_dim == TEXT_DIM
    stats = json.loads((run / "stats.json").read_text())
    assert stats["mean_pose"] == json.loads((features / "dataset.json").read_text())["mean_pose"]
    assert (run / "skeleton.bvh").is_file()


def test_train_same_seed_same_losses(features: Path, tmp_path: Path) -> None:
    a = train(features, tmp_path / "a", tiny_config(epochs=1))
    b = train(features, tmp_path / "b", tiny_config(epochs=1))
    c = train(features, tmp_path / "c", tiny_config(epochs=1, seed=1))
    keys = ("mse", "velocity", "wgan", "d_loss", "val_mse")
    assert [a[0][k] for k in keys] == [b[0][k] for k in keys]
    assert [a[0][k] for k in keys] != [c[0][k] for k in keys]


def test_train_resume_equals_uninterrupted_run(features: Path, tmp_path: Path) -> None:
    full = train(features, tmp_path / "full", tiny_config(epochs=2))
    train(features, tmp_path / "split", tiny_config(epochs=1))
    resumed = train(features, tmp_path / "split", tiny_config(epochs=99, seed=7), resume=True, epochs=2)
    drop = ("frames_per_second", "seconds")
    assert [{k: v for k, v in r.items() if k not in drop} for r in resumed] == [
        {k: v for k, v in r.items() if k not in drop} for r in full
    ]
    a = load_checkpoint(tmp_path / "full" / "checkpoints" / "last.pt")["generator"]
    b = load_checkpoint(tmp_path / "split" / "checkpoints" / "last.pt")["generator"]
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert len(read_log(tmp_path / "split")) == 2


def test_train_loss_decreases_on_learnable_data(tmp_path: Path) -> None:
    """Teacher forced, no adversarial term: plain regression of a pose that follows the MFCCs."""
    features = make_features(tmp_path / "features", clips=2, frames=80, learnable=True)
    config = tiny_config(epochs=5, lr=3e-3, batch_size=4, max_batches=None, w_wgan=0.0, feedback_end=0.0)
    rows = train(features, tmp_path / "run", config)
    assert rows[-1]["mse"] < 0.5 * rows[0]["mse"]


def test_feedback_probability_ramps_from_teacher_forcing_to_free_running() -> None:
    config = TrainConfig(feedback_ramp_epochs=10)
    assert feedback_probability(config, 1) == 0.0
    assert feedback_probability(config, 6) == pytest.approx(0.5)
    assert feedback_probability(config, 11) == feedback_probability(config, 100) == 1.0


def test_train_config_json_round_trip_and_typos() -> None:
    config = tiny_config()
    assert TrainConfig.from_dict(json.loads(json.dumps(config.to_dict()))) == config
    with pytest.raises(ValueError, match="unknown"):
        TrainConfig.from_dict({"epoch": 3})


def test_run_command_line(features: Path, tmp_path: Path) -> None:
    cfg = tmp_path / "cfg.json"
    body = tiny_config().to_dict()
    cfg.write_text(json.dumps(body))
    parser = argparse.ArgumentParser()
    train_module.add_arguments(parser)
    args = parser.parse_args([str(features), "--out", str(tmp_path / "run"), "--config", str(cfg), "--epochs", "1"])
    assert train_module.run(args) == 0
    assert [r["epoch"] for r in read_log(tmp_path / "run")] == ["1"]


def test_the_wgan_gp_critic_is_unbounded_and_separates_real_from_generated(tmp_path: Path) -> None:
    """The paper's critic as written (sigmoid) and the usual WGAN-GP one both train; the GP one logs its
    penalty, gives scores outside (0, 1) and scores real gestures above generated ones."""
    features = make_features(tmp_path / "features", clips=2, frames=80, learnable=True)
    config = tiny_config(epochs=4, batch_size=4, max_batches=None, critic="wgan-gp", critic_steps=3, lr=1e-3)
    rows = train(features, tmp_path / "gp", config)
    assert all(r["gradient_penalty"] > 0 for r in rows)
    assert not all(0 < r[k] < 1 for r in rows for k in ("d_real", "d_fake"))  # no sigmoid
    paper = train(features, tmp_path / "paper", tiny_config(epochs=2, batch_size=4, max_batches=None, critic="paper"))
    assert all(0 < r[k] < 1 for r in paper for k in ("d_real", "d_fake")) and paper[-1]["gradient_penalty"] == 0
    with pytest.raises(ValueError, match="critic must be"):
        TrainConfig.from_dict({"critic": "hinge"})
    assert TrainConfig().critic == "wgan-gp"  # the default: it scored better (README, Train and export)


def test_a_gradient_penalty_critic_learns_to_tell_moving_from_still_gestures() -> None:
    torch.manual_seed(0)
    model = ModelConfig(text_dim=TEXT_DIM, gru_hidden=8)
    critic = train_module.GestureDiscriminator(model, sigmoid=False)
    # WGAN-GP's own optimiser settings: at lr 1e-3, betas (0.5, 0.9) whether the critic learned at all depended
    # on the CPU's rounding (it did on AVX-512, not on AVX2); at these it learns on both, by a margin of 12-18.
    opt = torch.optim.Adam(critic.parameters(), lr=1e-4, betas=(0.0, 0.9))
    t = torch.arange(40.0)[None, :, None]
    real = torch.sin(t / 3 + torch.rand(8, 1, 45) * 6)  # moving
    fake = torch.zeros(8, 40, 45) + 0.1 * torch.randn(8, 40, 45)  # nearly still
    text, audio = torch.randn(8, 40, TEXT_DIM), torch.randn(8, 40, 26)
    for _ in range(40):
        loss = critic(text, audio, fake).mean() - critic(text, audio, real).mean()
        loss = loss + 10.0 * train_module.gradient_penalty(critic, text, audio, real, fake)
        opt.zero_grad()
        loss.backward()
        opt.step()
    with torch.no_grad():
        assert (critic(text, audio, real).mean() - critic(text, audio, fake).mean()) > 1.0


def test_config_is_json_inline_or_a_file_and_a_bad_one_says_why(tmp_path: Path) -> None:
    from exporter.errors import ExporterError
    from exporter.train import read_config

    inline = read_config('{"batch_size": 16, "lr": 3e-4, "model": {"use_text": false}}')
    assert (inline.batch_size, inline.lr, inline.model.use_text) == (16, 3e-4, False)
    (tmp_path / "c.json").write_text('{"batch_size": 8}')
    assert read_config(str(tmp_path / "c.json")).batch_size == 8
    for given, said in (('{"batch_size": 16, "nope": 1}', "unknown TrainConfig keys ['nope']"),
                        ('{"batch_size": 16', "not valid JSON"), (str(tmp_path / "none.json"), "No such file"),
                        ('{"critic": "best"}', "critic must be one of")):
        with pytest.raises(ExporterError, match=re.escape(said)):
            read_config(given)


def test_a_second_run_into_a_run_folder_is_refused_and_resume_must_go_further(features: Path, tmp_path: Path) -> None:
    """Starting over in place once overwrote last.pt and the log but kept the old epoch checkpoints, which an
    averaged export then mixed with the new run's."""
    run = tmp_path / "run"
    train(features, run, tiny_config(epochs=1))
    with pytest.raises(ExporterError, match=r"already holds a run .*pass --resume to continue it, or give a new --out"):
        train(features, run, tiny_config(epochs=1))
    with pytest.raises(ExporterError, match="the run has trained 1 epochs already; give the total to reach, more than 1"):
        train(features, run, tiny_config(), resume=True, epochs=1)
    assert len(read_log(run)) == 1


@pytest.mark.parametrize(("change", "message"), [
    ({"batch_size": 0}, "batch_size must be a whole number of at least 1, not 0"),
    ({"segment_hop": 0}, "segment_hop must be a whole number of at least 1"),
    ({"segment_frames": 16}, "segment_frames must be a whole number of at least 36"),
    ({"lr": "fast"}, "lr must be a number of at least 0, not 'fast'"),
    ({"max_batches": 0}, "max_batches must be a whole number of at least 1, or null for all"),
    ({"device": "tpu"}, "device must be auto, cpu or cuda"),
    ({"model": {"audio_kind": "wav2vec"}}, "audio_kind 'wav2vec' unknown"),
])
def test_training_settings_that_cannot_train_are_refused_by_name(change: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        TrainConfig.from_dict(change)


def test_train_command_refuses_nothing_to_train_and_settings_resume_would_ignore(
        features: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from exporter.__main__ import main

    assert main(["train", str(features), "--out", str(tmp_path / "r"), "--epochs", "0"]) == 2
    assert "--epochs: epochs must be a whole number of at least 1, not 0" in capsys.readouterr().err
    assert main(["train", str(features), "--out", str(tmp_path / "r"), "--resume", "--seed", "3"]) == 2
    assert "--config and --seed cannot change them" in capsys.readouterr().err
    (tmp_path / "file").write_text("")
    assert main(["train", str(features), "--out", str(tmp_path / "file" / "run"), "--config",
                 json.dumps({"max_batches": 1, "epochs": 1})]) == 2
    error = capsys.readouterr().err
    assert error.startswith("error: ") and "Traceback" not in error and "check the paths given" in error
