"""Bring your own data, end to end, through the commands the README gives: a GENEA-layout corpus → `exporter
dataset` → `exporter train` → `exporter export` into a store of its own → the service serves it."""

from __future__ import annotations

import json
import time
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from app.main import create_app
from app.settings import Settings
from exporter.__main__ import main as exporter
from exporter.dataset import DEFAULT_TEXT_ENCODER
from tests.api.conftest import speech_wav, words_json

REPO = Path(__file__).resolve().parents[1]


@pytest.mark.slow  # trains a few batches and exports: about a minute on two cores
def test_a_corpus_of_ones_own_becomes_a_served_model(tmp_path: Path) -> None:
    corpus, features, run, store = (tmp_path / name for name in ("corpus", "features", "run", "store"))
    assert exporter(["synth", str(corpus), "--minutes", "1.5", "--seed", "5", "--clip-seconds", "20",
                     "--speech", "builtin"]) == 0  # stands in for a user's Audio/, Motion/, Transcripts/
    assert exporter(["dataset", str(corpus), "--out", str(features), "--text-encoder", str(REPO / DEFAULT_TEXT_ENCODER)]) == 0
    config = tmp_path / "train.json"
    config.write_text(json.dumps({"batch_size": 8, "max_batches": 3, "val_max_clips": 1, "device": "cpu"}))
    assert exporter(["train", str(features), "--out", str(run), "--epochs", "1", "--config", str(config)]) == 0
    assert exporter(["export", str(run), "--out", str(store / "mine")]) == 0  # copies the run's text encoder

    settings = Settings(model_store=store, data_dir=tmp_path / "var", job_workers=0)
    with TestClient(create_app(settings)) as client:
        deadline = time.monotonic() + 60  # the store loads its bundles in the background
        while (ready := client.get("/health/ready")).status_code != 200 and time.monotonic() < deadline:
            time.sleep(0.1)
        assert ready.json()["default_model"] == "mine", ready.text
        response = client.post("/v1/gestures", params={"model": "mine", "seed": 3, "format": "json"}, files={
            "audio": ("s.wav", speech_wav(3.0), "audio/wav"), "transcript": ("w.json", words_json(6, 3.0))})
    assert response.status_code == 200, response.text
    motion = response.json()
    assert motion["model"]["name"] == "mine" and motion["frame_count"] == 60 and len(motion["frames"]) == 60
