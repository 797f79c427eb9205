"""The item queue: huey on SQLite (one machine) or Redis (replicas). It carries only item references.

huey drops a task its worker dequeued and then died with, so the queue is not trusted to keep work:
the job store is the truth, and :class:`app.jobs.runner.JobRunner` re-enqueues items whose worker's
lease ran out.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from pathlib import Path

import redis
from huey import RedisHuey, SqliteHuey
from huey.api import Huey

from app.errors import JobsUnavailable
from app.jobs.redis_store import REDIS_TIMEOUTS, reported_when_down

QUEUE_NAME = "gesture-items"
log = logging.getLogger("app.jobs")


class ItemQueue:
    """``put(job_id, item)`` enqueues; ``take()`` runs the next item with ``handler`` (or returns False)."""

    def __init__(self, url: str | None, data_dir: Path) -> None:
        self.handler: Callable[[str, str], None] | None = None  # set by the process that runs workers
        if url is None or url.startswith("sqlite:"):
            data_dir.mkdir(parents=True, exist_ok=True)
            self.huey: Huey = SqliteHuey(QUEUE_NAME, filename=str(data_dir / "queue.sqlite3"), results=False)
            self.blocking = False
        else:
            pool = redis.ConnectionPool.from_url(url, **REDIS_TIMEOUTS)
            self.huey = RedisHuey(QUEUE_NAME, connection_pool=pool, results=False, blocking=True, read_timeout=1)
            self.blocking = True
        self._task = self.huey.task(name="run_item")(self._dispatch)

    def _dispatch(self, job_id: str, item: str) -> None:
        if self.handler is None:
            raise RuntimeError("this process runs no job workers")
        try:
            self.handler(job_id, item)
        except JobsUnavailable as exc:  # the store went away mid-item: its lease runs out and the reaper retries it
            log.warning("job item left to the reaper: the job store is unavailable",
                        extra={"job": job_id, "item": item, "error": exc.detail[:200]})

    @reported_when_down
    def put(self, job_id: str, item: str) -> None:
        self._task(job_id, item)

    def take(self) -> bool:
        """Run one queued item in this thread; False when the queue was empty (Redis waits up to 1 s)."""
        task = self.huey.dequeue()
        if task is None:
            return False
        self.huey.execute(task)
        return True

    @reported_when_down
    def pending(self) -> int:
        return int(self.huey.pending_count())

    def close(self) -> None:
        self.huey.storage.close()
