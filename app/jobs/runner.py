"""Job workers: threads that take items off the queue and run them, and a reaper that loses nothing.

An item is *claimed* in the job store with a lease that its worker renews while it runs. A worker
killed mid-item stops renewing; the reaper (in every process that runs workers) puts an item whose
lease ran out back on the queue, so another worker (this process after a restart, or another replica)
takes it up within about a lease. A claim refuses finished items, so a restart never runs one again;
the result is written under a temporary name and renamed, so exactly one whole result is visible.
"""

from __future__ import annotations

import logging
import os
import socket
import threading
import time
import uuid
from collections.abc import Callable
from dataclasses import replace

from app.errors import Cancelled, GestureError, JobsUnavailable, storage_full
from app.jobs.files import RESULT_SUFFIX
from app.jobs.manager import JobManager
from app.jobs.models import TERMINAL, Item, Job
from app.jobs.redis_store import DOWN
from app.service import GestureOptions, GestureService

log = logging.getLogger("app.jobs")
MAX_ATTEMPTS = 3  # an item whose worker died this often (say, killed for memory) fails instead
ORPHAN_AGE = 600.0  # seconds before a folder with no job record is removed


class JobRunner:
    """``workers`` threads running items, plus the reaper; ``stop()`` hands running items back to the queue."""

    def __init__(self, manager: JobManager, service: GestureService, *, workers: int, lease_seconds: float,
                 retention_seconds: float, on_item: Callable[[str], None] = lambda status: None) -> None:
        self.manager = manager
        self.service = service
        self.workers = workers
        self.lease = lease_seconds
        self.retention = retention_seconds
        self.on_item = on_item  # metrics hook: called with each item's final status
        self.id = f"{socket.gethostname()}:{os.getpid()}:{uuid.uuid4().hex[:6]}"
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self.manager.queue.handler = self.run_item

    # -- lifecycle ------------------------------------------------------------------------------------

    def start(self) -> None:
        for i in range(self.workers):
            self._threads.append(threading.Thread(target=self._work, name=f"job-worker-{i}", daemon=True))
        if self.workers:
            self._threads.append(threading.Thread(target=self._reap_loop, name="job-reaper", daemon=True))
        for thread in self._threads:
            thread.start()
        log.info("job workers started", extra={"workers": self.workers, "worker_id": self.id})

    def stop(self, timeout: float = 30.0) -> None:
        self._stop.set()
        deadline = time.monotonic() + timeout
        for thread in self._threads:
            thread.join(max(0.0, deadline - time.monotonic()))
        self._threads.clear()

    def _work(self) -> None:
        while not self._stop.is_set():
            try:
                if not self.manager.queue.take() and not self.manager.queue.blocking:
                    self._stop.wait(0.2)
            except DOWN as exc:  # Redis out of reach: one line, not a traceback every two seconds
                log.warning("job queue unavailable", extra={"error": str(exc)[:300]})
                self._stop.wait(5.0)
            except Exception:  # anything else is a bug: said with its traceback; the worker lives on
                log.exception("job queue failed")
                self._stop.wait(2.0)

    # -- one item -------------------------------------------------------------------------------------

    def run_item(self, job_id: str, name: str) -> None:
        """The queue's task: claim, run, store the result; every outcome is written to the job store."""
        claimed = self._update(job_id, lambda job: self._claim(job, name))
        if claimed is None or claimed[1] is None:
            return  # the job is gone, or the item finished, cancelled, or alive elsewhere
        job, item = claimed
        assert isinstance(item, Item)
        files = self.manager.files
        try:
            with _Lease(self, job_id, name, self._me()) as lease:
                audio = files.audio(job_id, name).read_bytes()
                path = files.transcript(job_id, name)
                transcript = path.read_bytes() if item.has_transcript else None
                options = replace(GestureOptions(**job.options), seed=item.seed)
                rendered = self.service.render_now(audio, transcript, options,
                                                   lambda: self._stop.is_set() or lease.lost.is_set())
                result = name + RESULT_SUFFIX[options.format]
                files.write_atomic(files.result(job_id, result), rendered.body or b"")
        except Cancelled:
            self._end_cancelled(job_id, name)
            return
        except GestureError as exc:
            self._finish(job_id, name, "failed", error={"status": exc.status, "code": exc.code, "title": exc.title,
                                                         "detail": exc.detail})
            return
        except Exception as exc:  # a bug (or a full disk): the item fails with a reason, the worker lives on
            if isinstance(exc, FileNotFoundError) and self._deleted(job_id):
                log.info("job deleted while its item ran", extra={"job": job_id, "item": name})
                self.manager.files.remove(job_id)  # what the write made again after the delete removed it
                return
            if (full := storage_full(exc)) is not None:
                log.warning("job item failed: storage full", extra={"job": job_id, "item": name, "error": str(exc)[:200]})
                self._finish(job_id, name, "failed", error={
                    "status": full.status, "code": full.code, "title": full.title,
                    "detail": "The item's result could not be stored: the service's data directory is full. Submit "
                              "the item again once space is freed."})
                return
            log.exception("job item failed", extra={"job": job_id, "item": name, "worker": self._me()})
            self._finish(job_id, name, "failed", error={"status": 500, "code": "internal-error",
                                                         "title": "Internal error",
                                                         "detail": f"The item failed in the service ({type(exc).__name__}); "
                                                                   "report the job id."})
            return
        headers = {k: v for k, v in rendered.headers.items() if k.startswith("X-Gesture-")}
        self._finish(job_id, name, "succeeded", result=result, headers=headers, transcript_read=rendered.transcript)

    def _claim(self, job: Job, name: str) -> Item | None:
        item = job.item(name)
        now = time.time()
        if item is None or job.cancel_requested or item.status in TERMINAL:
            return None
        if item.status == "running" and (item.lease_until or 0) > now:
            return None
        if item.attempts >= MAX_ATTEMPTS:
            item.status, item.finished, item.worker, item.lease_until = "failed", now, None, None
            item.error = {"status": 500, "code": "worker-lost", "title": "The worker was lost",
                          "detail": f"The item's worker stopped {item.attempts} times while running it (for "
                                    "instance killed for memory); try a shorter clip or report the job id."}
            job.touch_times(now)
            return None
        item.status, item.worker, item.lease_until = "running", self._me(), now + self.lease
        item.attempts += 1
        item.started = now
        job.touch_times(now)
        return replace(item)

    def _end_cancelled(self, job_id: str, name: str) -> None:
        if self._stop.is_set():  # shutting down: hand the item back rather than lose it
            def release(job: Job) -> bool:
                item = job.item(name)
                if item is None or item.worker != self._me() or item.status != "running" or job.cancel_requested:
                    return False
                item.status, item.worker, item.lease_until = "queued", None, None
                item.attempts -= 1  # a clean hand-back is not a failed attempt
                return True

            outcome = self._update(job_id, release)
            if outcome is not None and outcome[1]:
                self.manager.queue.put(job_id, name)
                log.info("job item handed back at shutdown", extra={"job": job_id, "item": name})
                return
        self._finish(job_id, name, "cancelled")

    def _finish(self, job_id: str, name: str, status: str, **fields: object) -> None:
        def change(job: Job) -> bool:
            item = job.item(name)
            if item is None or item.worker != self._me() or item.status != "running":
                return False  # the lease was lost and another worker owns the item now
            now = time.time()
            item.status = "cancelled" if job.cancel_requested and status == "succeeded" else status  # type: ignore[assignment]
            item.finished, item.lease_until = now, None
            for key, value in fields.items():
                setattr(item, key, value)
            job.touch_times(now)
            return True

        outcome = self._update(job_id, change)
        if outcome is None:  # deleted while running: drop what was written
            self.manager.files.remove(job_id)
        elif outcome[1]:
            self.on_item(status)
            log.info("job item finished", extra={"job": job_id, "item": name, "status": status})

    def _me(self) -> str:
        """This worker thread's name in the store: claims and leases are per thread."""
        return f"{self.id}/{threading.current_thread().name}"

    def _deleted(self, job_id: str) -> bool:
        """Whether the job is gone from the store (a DELETE while its item ran removed its files too)."""
        try:
            return self.manager.store.get(job_id) is None
        except Exception:  # the store out of reach: not known to be deleted, so the item fails as it would
            return False

    def _update(self, job_id: str, change: Callable[[Job], object]) -> tuple[Job, object] | None:
        return self.manager.store.update(job_id, change)  # type: ignore[return-value]

    # -- the reaper -----------------------------------------------------------------------------------

    def _reap_loop(self) -> None:
        interval = max(0.5, min(10.0, self.lease / 3))
        while not self._stop.wait(interval):
            try:
                self.reap()
            except (JobsUnavailable, *DOWN) as exc:
                log.warning("job reaper waits for the job store", extra={"error": str(exc)[:300]})
            except Exception:
                log.exception("job reaper failed; trying again")

    def reap(self, now: float | None = None) -> None:
        """Requeue items whose worker is gone, items never enqueued, and expire old jobs with their files."""
        now = time.time() if now is None else now
        rows = self.manager.store.index()
        queue_empty = self.manager.queue.pending() == 0
        for row in rows:
            if row.finished is None:  # active, or cancelled with an item whose worker may have died
                for name in self._lost_items(row.id, now, queue_empty):
                    log.warning("job item lost its worker; queued again", extra={"job": row.id, "item": name})
                    self.manager.queue.put(row.id, name)
            elif row.finished is not None and now - row.finished > self.retention:
                self.manager.store.delete(row.id)
                self.manager.files.remove(row.id)
                log.info("job expired", extra={"job": row.id})
        known = {row.id for row in rows}
        for name in self.manager.files.orphans(known):
            folder = self.manager.files.folder(name)
            if now - folder.stat().st_mtime > ORPHAN_AGE:
                self.manager.files.remove(name)

    def _lost_items(self, job_id: str, now: float, queue_empty: bool) -> list[str]:
        def change(job: Job) -> list[str]:
            lost = []
            for item in job.items:
                expired = item.status == "running" and (item.lease_until or 0) < now
                # queued, but the queue is empty and the job is older than a lease: its message was lost
                unqueued = (item.status == "queued" and queue_empty and now - job.created > self.lease
                            and not job.cancel_requested)
                if expired and job.cancel_requested:
                    item.status, item.finished, item.lease_until = "cancelled", now, None
                elif expired or unqueued:
                    item.status, item.worker, item.lease_until = "queued", None, None
                    lost.append(item.name)
            job.touch_times(now)
            return lost

        outcome = self.manager.store.update(job_id, change)
        return outcome[1] if outcome else []


class _Lease:
    """Renews a running item's lease from its own thread while the item runs, so no long step (the features
    of a 300-s clip, the BVH writing) lets it lapse; ``lost`` is set when the job was cancelled, deleted or
    the item taken over. A store that is briefly unreachable costs a warning, not the item."""

    def __init__(self, runner: JobRunner, job_id: str, name: str, worker: str) -> None:
        self.runner, self.job_id, self.name, self.worker = runner, job_id, name, worker
        self.lost = threading.Event()
        self._done = threading.Event()
        self._thread = threading.Thread(target=self._renew_loop, name=f"lease-{name}"[:32], daemon=True)

    def __enter__(self) -> _Lease:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._done.set()
        self._thread.join()

    def _renew_loop(self) -> None:
        while not self._done.wait(self.runner.lease / 3):
            try:
                outcome = self.runner.manager.store.update(self.job_id, self._renew)
            except Exception:  # the current lease still holds; try again at the next beat
                log.warning("job lease not renewed; retrying", exc_info=True,
                            extra={"job": self.job_id, "item": self.name})
                continue
            if outcome is None or outcome[1]:
                self.lost.set()
                return

    def _renew(self, job: Job) -> bool:
        item = job.item(self.name)
        if item is None or item.worker != self.worker or item.status != "running" or job.cancel_requested:
            return True
        item.lease_until = time.time() + self.runner.lease
        return False
