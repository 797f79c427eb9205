"""Fixtures shared by the whole suite."""

from __future__ import annotations

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
GENEA_DIR = REPO.parent / "shared" / "data" / "genea"


@pytest.fixture(scope="session")
def genea_dir() -> Path:
    """The real GENEA reference files beside the checkout; the test is skipped when they are absent."""
    if not (GENEA_DIR / "sample_genea2020_skeleton.bvh").is_file():
        pytest.skip(f"GENEA reference data not found at {GENEA_DIR}")
    return GENEA_DIR
