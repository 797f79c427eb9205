"""Job fixtures: a store of either backend (SQLite file, real Redis), and a manager + runner on the tiny bundle."""

from __future__ import annotations

import itertools
from collections.abc import Iterator
from pathlib import Path

import pytest
import redis

from app.inference.store import ModelStore
from app.jobs.files import JobFiles
from app.jobs.manager import JobLimits, JobManager
from app.jobs.queue import ItemQueue
from app.jobs.redis_store import RedisJobStore
from app.jobs.runner import JobRunner
from app.jobs.sqlite_store import SqliteJobStore
from app.jobs.store import JobStore
from app.pool import InferencePool
from app.service import GestureService
from tests.fixtures.tiny_bundle import build_tiny_bundle

_prefixes = itertools.count()


@pytest.fixture(params=["sqlite", "redis"])
def backend(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[tuple[str | None, Path]]:
    """(GESTURE_JOBS_URL, data dir): None = SQLite under the data dir; a fresh Redis database otherwise."""
    if request.param == "sqlite":
        yield None, tmp_path
        return
    url = request.getfixturevalue("redis_url")
    redis.Redis.from_url(url).flushdb()
    yield url, tmp_path


@pytest.fixture
def store(backend: tuple[str | None, Path]) -> Iterator[JobStore]:
    url, data = backend
    job_store: JobStore = SqliteJobStore(data / "jobs.sqlite3") if url is None else RedisJobStore(url)
    yield job_store
    job_store.close()


@pytest.fixture(scope="session")
def tiny_service(tmp_path_factory: pytest.TempPathFactory) -> GestureService:
    folder = tmp_path_factory.mktemp("store")
    build_tiny_bundle(folder, "tiny")
    models = ModelStore(folder, default="tiny")
    models.discover()
    models.load()
    return GestureService(models, InferencePool(1, 1))


def make_manager(url: str | None, data: Path, service: GestureService, **limits: object) -> JobManager:
    job_store: JobStore = SqliteJobStore(data / "jobs.sqlite3") if url is None else RedisJobStore(url)
    return JobManager(job_store, ItemQueue(url, data), JobFiles(data), JobLimits(**limits),  # type: ignore[arg-type]
                      check_model=lambda name: service.store.get(name) and None)


@pytest.fixture
def manager(backend: tuple[str | None, Path], tiny_service: GestureService) -> JobManager:
    return make_manager(*backend, tiny_service)


@pytest.fixture
def runner(manager: JobManager, tiny_service: GestureService) -> Iterator[JobRunner]:
    """A runner with no threads started: tests call run_item / reap themselves."""
    job_runner = JobRunner(manager, tiny_service, workers=0, lease_seconds=5.0, retention_seconds=3600.0)
    yield job_runner
    job_runner.stop()
