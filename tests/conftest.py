"""Fixtures shared by the whole suite."""

from __future__ import annotations

from collections.abc import Iterator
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


@pytest.fixture(scope="session")
def redis_url(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    """A real redis-server for this test session (see tests/fixtures/redis_server.py)."""
    from tests.fixtures.redis_server import redis_server

    yield from redis_server(tmp_path_factory.mktemp("redis"))
