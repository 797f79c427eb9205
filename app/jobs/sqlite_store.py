"""SQLite job store (WAL): one machine, no server; safe across threads and processes sharing the file."""

from __future__ import annotations

import json
import sqlite3
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TypeVar

from app.jobs.models import ACTIVE, Job
from app.jobs.store import IndexRow, KeyRecord

T = TypeVar("T")

_SCHEMA = """
create table if not exists jobs (
    id text primary key, owner text not null, status text not null,
    created real not null, finished real, doc text not null);
create index if not exists jobs_created on jobs (created);
create table if not exists idempotency (
    owner text not null, key text not null, fingerprint text not null, job_id text, created real not null,
    primary key (owner, key));
"""


class SqliteJobStore:
    """A connection per thread; writes in ``BEGIN IMMEDIATE`` transactions so read-modify-write is atomic."""

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._local = threading.local()
        self._connections: list[sqlite3.Connection] = []
        self._lock = threading.Lock()
        self._db().executescript(_SCHEMA)

    def _db(self) -> sqlite3.Connection:
        db = getattr(self._local, "db", None)
        if db is None:
            db = sqlite3.connect(self.path, timeout=30, isolation_level=None, check_same_thread=False)
            db.execute("pragma journal_mode=wal")
            db.execute("pragma synchronous=normal")  # WAL + normal: durable at checkpoints, never corrupt
            self._local.db = db
            with self._lock:
                self._connections.append(db)
        return db

    @contextmanager
    def _write(self) -> Iterator[sqlite3.Connection]:
        db = self._db()
        db.execute("begin immediate")
        try:
            yield db
            db.execute("commit")
        except BaseException:
            if db.in_transaction:  # never leave this thread's connection holding the write lock
                db.execute("rollback")
            raise

    @staticmethod
    def _row(job: Job) -> tuple[str, str, str, float, float | None, str]:
        return (job.id, job.owner, job.status, job.created, job.finished, json.dumps(job.to_dict()))

    def insert(self, job: Job, max_active: int | None = None) -> bool:
        with self._write() as db:
            if max_active is not None:
                marks = ", ".join("?" * len(ACTIVE))
                (active,) = db.execute(f"select count(*) from jobs where status in ({marks})", sorted(ACTIVE)).fetchone()
                if active >= max_active:
                    return False
            db.execute("insert into jobs values (?, ?, ?, ?, ?, ?)", self._row(job))
        return True

    def get(self, job_id: str) -> Job | None:
        row = self._db().execute("select doc from jobs where id = ?", (job_id,)).fetchone()
        return Job.from_dict(json.loads(row[0])) if row else None

    def get_many(self, job_ids: list[str]) -> list[Job]:
        return [job for job in map(self.get, job_ids) if job is not None]

    def update(self, job_id: str, change: Callable[[Job], T]) -> tuple[Job, T] | None:
        with self._write() as db:
            row = db.execute("select doc from jobs where id = ?", (job_id,)).fetchone()
            if row is None:
                return None
            job = Job.from_dict(json.loads(row[0]))
            value = change(job)
            _, _, status, _, finished, doc = self._row(job)
            db.execute("update jobs set status = ?, finished = ?, doc = ? where id = ?",
                       (status, finished, doc, job_id))
        return job, value

    def delete(self, job_id: str) -> None:
        with self._write() as db:
            db.execute("delete from jobs where id = ?", (job_id,))
            db.execute("delete from idempotency where job_id = ?", (job_id,))

    def index(self) -> list[IndexRow]:
        rows = self._db().execute("select id, owner, status, created, finished from jobs order by created desc")
        return [IndexRow(*row) for row in rows]

    def claim_key(self, owner: str, key: str, fingerprint: str, *, now: float, stale_after: float) -> KeyRecord | None:
        with self._write() as db:
            row = db.execute("select fingerprint, job_id, created from idempotency where owner = ? and key = ?",
                             (owner, key)).fetchone()
            if row is not None and not (row[1] is None and now - row[2] > stale_after):
                return KeyRecord(*row)
            db.execute("insert or replace into idempotency values (?, ?, ?, null, ?)", (owner, key, fingerprint, now))
        return None

    def bind_key(self, owner: str, key: str, job_id: str) -> None:
        with self._write() as db:
            db.execute("update idempotency set job_id = ? where owner = ? and key = ?", (job_id, owner, key))

    def drop_key(self, owner: str, key: str) -> None:
        with self._write() as db:
            db.execute("delete from idempotency where owner = ? and key = ?", (owner, key))

    def close(self) -> None:
        with self._lock:
            for db in self._connections:
                db.close()
            self._connections.clear()
        self._local = threading.local()
