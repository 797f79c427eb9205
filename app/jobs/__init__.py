"""Batch jobs: a job store (the truth), an item queue (huey), the data directory, and workers.

``GESTURE_JOBS_URL`` unset keeps everything embedded (SQLite under ``GESTURE_DATA_DIR``, workers in the
service process); ``redis://`` lets replicas share one store and queue, with the data directory a shared
volume. See DESIGN section 6.1.
"""

from __future__ import annotations

from collections.abc import Callable

from app.jobs.files import JobFiles
from app.jobs.manager import JobLimits, JobManager
from app.jobs.queue import ItemQueue
from app.jobs.runner import JobRunner
from app.jobs.store import open_store
from app.service import GestureService
from app.settings import Settings


def build_jobs(settings: Settings, service: GestureService,
               on_item: Callable[[str], None] = lambda status: None) -> tuple[JobManager, JobRunner]:
    """Open the store and queue of ``settings`` (this touches the disk or Redis: call it at startup)."""
    limits = JobLimits(max_items=settings.max_job_items, max_audio_seconds=settings.max_job_audio_seconds,
                       max_item_seconds=settings.max_audio_seconds, max_active_jobs=settings.max_active_jobs,
                       retry_after=settings.retry_after_seconds, max_transcript_bytes=settings.max_transcript_bytes,
                       max_item_bytes=settings.max_upload_bytes)

    def check_model(name: str | None) -> None:
        service.store.get(name)  # raises ModelNotFound / ModelNotReady

    manager = JobManager(open_store(settings.jobs_url, settings.data_dir),
                         ItemQueue(settings.jobs_url, settings.data_dir), JobFiles(settings.data_dir), limits,
                         check_model=check_model)
    runner = JobRunner(manager, service, workers=settings.job_workers, lease_seconds=settings.job_lease_seconds,
                       retention_seconds=settings.job_retention_seconds, on_item=on_item)
    return manager, runner


__all__ = ["JobManager", "JobRunner", "build_jobs"]
