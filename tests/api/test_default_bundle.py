"""The committed default bundle, served as the README says (`python -m app`, no flags), on real inputs."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import numpy as np
import pytest

from app.inference import GestureModel
from app.inference.bundle import verify_bundle
from app.motion.bvh import read_bvh
from app.settings import DEFAULT_MODEL_STORE
from tests.api.conftest import REPO, Server, speech_wav

BUNDLES = sorted(p.parent for p in DEFAULT_MODEL_STORE.glob("*/manifest.json") if not p.parent.name.startswith("."))
STORE_LIMIT_BYTES = 40 * 1024 * 1024


def test_default_store_holds_a_valid_bundle_under_40_mib() -> None:
    assert BUNDLES, f"no bundle committed under {DEFAULT_MODEL_STORE}"
    for bundle in BUNDLES:
        manifest = verify_bundle(bundle)  # schema and every sha256, text encoder included
        assert manifest["features"]["text_dim"] == 384 and len(manifest["joints"]) == 15
        assert (bundle / "MODEL_CARD.md").is_file(), f"{bundle.name} has no model card"
    tracked = subprocess.run(["git", "ls-files", "-z", "model_store"], cwd=REPO, capture_output=True, check=True)
    files = [REPO / name for name in tracked.stdout.decode().split("\0") if name]
    assert sum(f.stat().st_size for f in files) < STORE_LIMIT_BYTES


def test_default_bundle_records_its_evaluation() -> None:
    for bundle in BUNDLES:
        table = json.loads((bundle / "manifest.json").read_text())["metrics"]["evaluation"]
        for row in ("ground_truth", "model", "mean_pose"):
            assert set(table[row]) >= {"speed", "acceleration", "jerk", "rmse", "fgd"}
        assert table["model"]["seeds_apart"]["mean"] > 0


def test_default_bundle_meets_the_quality_bar_on_held_out_speech() -> None:
    """What the committed default recorded (`exporter evaluate --record` on a held-out corpus of another seed,
    model card): nearer the truth than the mean pose by a quarter, moving like the truth, seeds that differ."""
    table = json.loads((BUNDLES[0] / "manifest.json").read_text())["metrics"]["evaluation"]
    model, truth, mean_pose = (table[row] for row in ("model", "ground_truth", "mean_pose"))
    assert table["samples"] >= 30
    assert model["rmse"]["mean"] <= 0.75 * mean_pose["rmse"]["mean"]
    for metric in ("acceleration", "jerk"):
        assert 0.8 <= model[metric]["mean"] / truth[metric]["mean"] <= 1.25, metric
    assert model["seeds_apart"]["mean"] >= 3.0  # cm between the hands of two seeds: visibly different
    assert model["fgd"] < 0.2 * mean_pose["fgd"]


def test_default_bundle_moves_like_a_person_on_real_speech() -> None:
    """What the committed default recorded on real spontaneous speech (`benchmarks.speech_motion --record`,
    model card): acceleration and jerk near the paper's Trinity ground truth, no joint left still."""
    real = json.loads((BUNDLES[0] / "manifest.json").read_text())["metrics"]["real_speech"]
    assert real["seconds"] > 20 and real["seeds"] >= 3
    assert 0.7 <= real["acceleration_vs_trinity"] <= 1.3 and 0.7 <= real["jerk_vs_trinity"] <= 1.3
    assert real["frozen_joints"] == [] and real["seeds_apart_cm"] >= 3.0


@pytest.fixture(scope="module")
def served(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    """`python -m app` as the README runs it: the committed store, default settings (job files in a tmp dir)."""
    data = tmp_path_factory.mktemp("default-data")
    srv = Server([sys.executable, "-m", "app", "--port", "{port}"], env={"GESTURE_DATA_DIR": str(data)})
    try:
        srv.wait_ready(timeout=60)
        yield srv
    finally:
        srv.stop()


def test_default_bundle_serves_bvh_for_a_real_transcript(served: Server, genea_dir: Path) -> None:
    """The GENEA 2020 Google-ASR transcript (26 s) with speech-like audio, as the README's curl sends it."""
    transcript = (genea_dir / "transcript_genea2020_google_asr.json").read_bytes()
    response = httpx.post(served.url + "/v1/gestures", params={"seed": 7, "fps": 30}, timeout=60,
                          files={"audio": ("speech.wav", speech_wav(27.0, rate=44100)),
                                 "transcript": ("words.json", transcript)})
    assert response.status_code == 200, response.text
    assert response.headers["X-Gesture-Transcript"] == "google-asr-json"
    motion = read_bvh(response.text)
    assert motion.fps == 30 and motion.n_frames == int(response.headers["X-Gesture-Frames"])
    assert {"Hips", "RightForeArm", "LeftHand", "Head"} <= set(motion.skeleton.names)
    assert np.isfinite(motion.values).all() and motion.values.std(axis=0).max() > 0.5  # it moves


def test_default_bundle_same_seed_same_motion_and_text_matters(served: Server) -> None:
    wav = speech_wav(6.0)
    words = json.dumps([{"word": w, "start": 0.5 * i, "end": 0.5 * i + 0.4}
                        for i, w in enumerate("I think all of you know this is not big".split())])

    def frames(transcript: str | None, seed: int) -> np.ndarray:
        files = {"audio": ("a.wav", wav)} | ({"transcript": ("t.json", transcript)} if transcript else {})
        response = httpx.post(served.url + "/v1/gestures", params={"format": "json", "seed": seed},
                              files=files, timeout=60)
        assert response.status_code == 200, response.text
        return np.asarray(response.json()["frames"])

    first = frames(words, 3)
    assert np.array_equal(first, frames(words, 3))
    assert not np.array_equal(first, frames(words, 4))
    assert not np.allclose(first, frames(None, 3))  # the words change the motion


def test_words_of_symbols_are_refused_before_the_text_encoder_runs(served: Server) -> None:
    """Words under the length limit but made of symbols, a token each: 40 make 3960 tokens, over the 356 that
    2 s of speech may hold, which would have cost the encoder 30 windows. Refused at once, and said why."""
    words = json.dumps([{"word": "<" * 99, "start": i * 0.04, "end": i * 0.04 + 0.03} for i in range(40)])
    for path in ("/v1/gestures", "/v1/jobs"):
        response = httpx.post(served.url + path, files={"audio": ("a.wav", speech_wav(2.0)), "transcript": ("a.json", words)},
                              params={"format": "json"}, timeout=60)
        if path == "/v1/jobs":  # accepted (the transcript parses); the item fails with the reason
            assert response.status_code == 202, response.text
            job = response.json()["id"]
            for _ in range(300):
                item = httpx.get(f"{served.url}/v1/jobs/{job}", timeout=10).json()["items"][0]
                if item["status"] in ("succeeded", "failed"):
                    break
                time.sleep(0.1)
            assert item["status"] == "failed" and item["error"]["code"] == "invalid-transcript", item
            assert "3960 sub-word tokens" in item["error"]["detail"]
        else:
            assert response.status_code == 422 and "3960 sub-word tokens" in response.json()["detail"], response.text


def test_default_bundle_loads_in_the_runtime() -> None:
    model = GestureModel.load(BUNDLES[0])
    assert model.text_encoder is not None and model.template.skeleton.index("Hips") == 0
