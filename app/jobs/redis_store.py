"""Redis job store: several replicas share it; documents change under WATCH / MULTI (optimistic locking)."""

from __future__ import annotations

import functools
import json
import logging
from collections.abc import Callable
from typing import Any, TypeVar

import redis

from app.errors import JobsUnavailable
from app.jobs.models import ACTIVE, Job
from app.jobs.store import IndexRow, KeyRecord

T = TypeVar("T")
PREFIX = "gesture:jobs:"
# A Redis that takes connections but never answers must not hold a job route (or the threads /metrics needs)
# for long: a few seconds, then the route's 503. Longer than the queue's one-second blocking wait.
REDIS_TIMEOUTS = {"socket_timeout": 3.0, "socket_connect_timeout": 2.0}
DOWN = (redis.ConnectionError, redis.TimeoutError)
log = logging.getLogger("app.jobs")


def reported_when_down(method: Callable[..., T]) -> Callable[..., T]:
    """Redis out of reach is a 503 that says so (and comes back with it), not a 500; where it is, the log says."""
    @functools.wraps(method)
    def call(*args: Any, **kwargs: Any) -> T:
        try:
            return method(*args, **kwargs)
        except DOWN as exc:
            log.warning("job store unreachable", extra={"error": str(exc)[:300]})
            raise JobsUnavailable("The job store (Redis, GESTURE_JOBS_URL) cannot be reached; batch jobs are back "
                                  "once it is. Retry shortly.", retry_after=5) from exc
    return call


def _every_method_reported(cls: type) -> type:
    for name, member in list(vars(cls).items()):
        if callable(member) and not name.startswith("_"):
            setattr(cls, name, reported_when_down(member))
    return cls


@_every_method_reported
class RedisJobStore:
    """``{prefix}doc:{id}`` holds the job, ``{prefix}index`` a hash of index rows, ``{prefix}key:...`` the keys."""

    def __init__(self, url: str, prefix: str = PREFIX) -> None:
        self.redis = redis.Redis.from_url(url, **REDIS_TIMEOUTS, health_check_interval=30)
        self.prefix = prefix
        self._index = prefix + "index"

    def _doc(self, job_id: str) -> str:
        return f"{self.prefix}doc:{job_id}"

    def _key(self, owner: str, key: str) -> str:
        return f"{self.prefix}key:{owner}:{key}"

    @staticmethod
    def _index_row(job: Job) -> str:
        return json.dumps({"owner": job.owner, "status": job.status, "created": job.created,
                           "finished": job.finished})

    def insert(self, job: Job, max_active: int | None = None) -> bool:
        with self.redis.pipeline() as pipe:
            while True:
                try:
                    if max_active is not None:  # the count holds until EXEC: any change to the index retries
                        pipe.watch(self._index)
                        rows = pipe.hvals(self._index)
                        if sum(json.loads(row)["status"] in ACTIVE for row in rows) >= max_active:
                            pipe.unwatch()
                            return False
                        pipe.multi()
                    pipe.set(self._doc(job.id), json.dumps(job.to_dict()), nx=True)
                    pipe.hset(self._index, job.id, self._index_row(job))
                    pipe.execute()
                    return True
                except redis.WatchError:  # another replica added or changed a job first: count again
                    continue

    def get(self, job_id: str) -> Job | None:
        raw = self.redis.get(self._doc(job_id))
        return Job.from_dict(json.loads(raw)) if raw else None

    def get_many(self, job_ids: list[str]) -> list[Job]:
        if not job_ids:
            return []
        raws = self.redis.mget([self._doc(i) for i in job_ids])
        return [Job.from_dict(json.loads(raw)) for raw in raws if raw]

    def update(self, job_id: str, change: Callable[[Job], T]) -> tuple[Job, T] | None:
        key = self._doc(job_id)
        with self.redis.pipeline() as pipe:
            while True:
                try:
                    pipe.watch(key)
                    raw = pipe.get(key)
                    if raw is None:
                        pipe.unwatch()
                        return None
                    job = Job.from_dict(json.loads(raw))
                    value = change(job)
                    pipe.multi()
                    pipe.set(key, json.dumps(job.to_dict()))
                    pipe.hset(self._index, job_id, self._index_row(job))
                    pipe.execute()
                    return job, value
                except redis.WatchError:  # another replica changed it first: read again
                    continue

    def delete(self, job_id: str) -> None:
        job = self.get(job_id)
        with self.redis.pipeline() as pipe:
            pipe.delete(self._doc(job_id))
            pipe.hdel(self._index, job_id)
            if job is not None and job.idempotency_key is not None:
                pipe.delete(self._key(job.owner, job.idempotency_key))
            pipe.execute()

    def index(self) -> list[IndexRow]:
        rows = [IndexRow(id=k.decode(), **json.loads(v)) for k, v in self.redis.hgetall(self._index).items()]
        return sorted(rows, key=lambda row: row.created, reverse=True)

    def claim_key(self, owner: str, key: str, fingerprint: str, *, now: float, stale_after: float) -> KeyRecord | None:
        name = self._key(owner, key)
        fresh = json.dumps({"fingerprint": fingerprint, "job_id": None, "created": now})
        with self.redis.pipeline() as pipe:
            while True:
                try:
                    pipe.watch(name)
                    raw = pipe.get(name)
                    if raw is not None:
                        record = KeyRecord(**json.loads(raw))
                        if not (record.job_id is None and now - record.created > stale_after):
                            pipe.unwatch()
                            return record
                    pipe.multi()
                    pipe.set(name, fresh)
                    pipe.execute()
                    return None
                except redis.WatchError:
                    continue

    def bind_key(self, owner: str, key: str, job_id: str) -> None:
        name = self._key(owner, key)
        raw = self.redis.get(name)
        if raw is not None:
            self.redis.set(name, json.dumps(json.loads(raw) | {"job_id": job_id}))

    def drop_key(self, owner: str, key: str) -> None:
        self.redis.delete(self._key(owner, key))

    def close(self) -> None:
        self.redis.close()
