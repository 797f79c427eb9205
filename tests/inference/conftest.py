"""Fixtures of the runtime tests: a tiny bundle built by the suite (no torch, no trained model)."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.fixtures.tiny_bundle import build_tiny_bundle


@pytest.fixture
def tiny_bundle(tmp_path: Path) -> Path:
    """A fresh, valid tiny bundle in its own model store (tmp_path/store/tiny); tests may tamper with it."""
    return build_tiny_bundle(tmp_path / "store")
