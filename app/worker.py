"""`python -m app worker`: a process that only runs job items (no HTTP), for scaling workers apart from the API.

It loads the same model store as the service, opens the same job store and queue (GESTURE_JOBS_URL,
GESTURE_DATA_DIR), runs GESTURE_JOB_WORKERS threads (at least one) and stops on SIGTERM or SIGINT,
handing a running item back to the queue.
"""

from __future__ import annotations

import logging
import signal
import threading

from app.main import build_runtime, open_jobs
from app.settings import Settings

log = logging.getLogger("app.worker")


def run_worker(settings: Settings) -> int:
    if settings.job_workers == 0:
        settings = settings.model_copy(update={"job_workers": 1})
    runtime = build_runtime(settings)
    stop = threading.Event()
    for signum in (signal.SIGTERM, signal.SIGINT):
        signal.signal(signum, lambda *_: stop.set())
    open_jobs(runtime)
    if runtime.runner is None:
        return 1
    runtime.store.discover()
    runtime.store.load()
    ok, why = runtime.store.readiness()
    if not ok:
        log.error("no model to run job items with", extra={"detail": why})
        return 1
    runtime.runner.start()
    stop.wait()
    log.info("worker stopping: running items go back to the queue")
    runtime.runner.stop(settings.shutdown_grace_seconds)
    runtime.pool.close(True)
    return 0
