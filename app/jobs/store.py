"""The job store: the source of truth for jobs (state, items, times, owner, idempotency keys).

Two backends share this protocol: SQLite (WAL) under the data directory for one machine, Redis for
several replicas. Both keep one JSON document per job and an index row (status, owner, times) for
listing, counting and the reaper, and change a document only by an atomic read-modify-write.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol, TypeVar

from app.jobs.models import Job

T = TypeVar("T")


@dataclass(frozen=True)
class IndexRow:
    """What listing, counting and the reaper need without reading whole documents."""

    id: str
    owner: str
    status: str
    created: float
    finished: float | None


@dataclass(frozen=True)
class KeyRecord:
    """An Idempotency-Key seen before: the request's fingerprint and its job (None while being accepted)."""

    fingerprint: str
    job_id: str | None
    created: float


class JobStore(Protocol):
    def insert(self, job: Job, max_active: int | None = None) -> bool:
        """Add a new job (its id is fresh); False, and nothing added, when ``max_active`` jobs are already
        queued or running (counted and added as one atomic step, so parallel submissions cannot pass it)."""

    def get(self, job_id: str) -> Job | None: ...

    def update(self, job_id: str, change: Callable[[Job], T]) -> tuple[Job, T] | None:
        """Apply ``change`` to the job atomically (it mutates the job and returns a value); None if gone."""

    def delete(self, job_id: str) -> None: ...

    def index(self) -> list[IndexRow]:
        """Every job's index row, newest first."""

    def get_many(self, job_ids: list[str]) -> list[Job]: ...

    def claim_key(self, owner: str, key: str, fingerprint: str, *, now: float, stale_after: float) -> KeyRecord | None:
        """Reserve an idempotency key; None when this request now holds it, else the earlier record.

        A reservation whose request never finished (its process died) is taken over after ``stale_after``.
        """

    def bind_key(self, owner: str, key: str, job_id: str) -> None: ...

    def drop_key(self, owner: str, key: str) -> None: ...

    def close(self) -> None: ...


def open_store(url: str | None, data_dir: Path) -> JobStore:
    """``None`` or ``sqlite:///path`` → SQLite (default under ``data_dir``); ``redis://`` → Redis."""
    if url is None or url.startswith("sqlite:"):
        from app.jobs.sqlite_store import SqliteJobStore

        path = Path(url.removeprefix("sqlite:///")) if url else data_dir / "jobs.sqlite3"
        return SqliteJobStore(path)
    if url.startswith(("redis://", "rediss://", "unix://")):
        from app.jobs.redis_store import RedisJobStore

        return RedisJobStore(url)
    raise ValueError(f"GESTURE_JOBS_URL must start with sqlite:/// or redis://, not {url.split(':')[0]}:")


__all__ = ["IndexRow", "JobStore", "KeyRecord", "open_store"]
