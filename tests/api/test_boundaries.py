"""Layering: the service never loads torch, transformers, librosa, scipy or the exporter; settings come from GESTURE_*."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from app.settings import Settings

REPO = Path(__file__).resolve().parents[2]


@pytest.mark.slow  # a fresh interpreter importing the app: a few seconds
def test_boundaries_app_main_loads_no_torch() -> None:
    code = ("import sys, app.main, app.client, app.worker; print(sorted(m for m in "
            "('torch', 'transformers', 'librosa', 'numba', 'scipy', 'exporter') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


@pytest.mark.slow  # a fresh interpreter: a second or two
def test_boundaries_libraries_load_no_web_framework_and_no_torch() -> None:
    """app.speech, app.motion and app.inference are plain libraries: no FastAPI, Starlette, torch."""
    libraries = "app.speech.audio, app.speech.acoustic, app.speech.text, app.speech.transcripts, " \
                "app.motion.bvh, app.motion.features, app.motion.kinematics, app.inference"
    code = (f"import sys, {libraries}; "
            "print(sorted(m for m in ('fastapi', 'starlette', 'torch', 'transformers') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_entry_point_keeps_blas_single_threaded_before_numpy_loads() -> None:
    """`python -m app` sets the BLAS thread counts before numpy can read them; an operator's value wins."""
    code = ("import os, sys; import app.__main__; "
            "print(os.environ['OPENBLAS_NUM_THREADS'], os.environ['OMP_NUM_THREADS'], 'numpy' in sys.modules)")
    env = {k: v for k, v in __import__("os").environ.items() if not k.endswith("_NUM_THREADS")}
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, check=True, env=env)
    assert out.stdout.split() == ["1", "1", "False"]
    env["OMP_NUM_THREADS"] = "4"
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, check=True, env=env)
    assert out.stdout.split() == ["1", "4", "False"]


def test_settings_from_environment(monkeypatch, tmp_path: Path) -> None:  # noqa: ANN001
    monkeypatch.setenv("GESTURE_MODEL_STORE", str(tmp_path))
    monkeypatch.setenv("GESTURE_API_KEYS", "a, b")
    monkeypatch.setenv("GESTURE_CORS_ORIGINS", '["https://x.example"]')
    monkeypatch.setenv("GESTURE_QUEUE_SIZE", "0")
    monkeypatch.setenv("GESTURE_MAX_WORDS", "7")
    settings = Settings()
    assert settings.model_store == tmp_path and settings.api_keys == ["a", "b"]
    assert settings.cors_origins == ["https://x.example"]
    assert settings.queue_size == 0 and settings.max_words == 7
    assert Settings(max_words=9).max_words == 9  # flags / code override the environment
