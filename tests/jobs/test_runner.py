"""Running items: results equal the synchronous bytes, leases, the reaper, hand-back, retention; both backends."""

from __future__ import annotations

import logging
import os
import time
from dataclasses import replace

import pytest

from app.errors import JobsUnavailable
from app.jobs.manager import JobManager
from app.jobs.models import Job
from app.jobs.runner import MAX_ATTEMPTS, JobRunner
from app.service import GestureOptions, GestureService
from tests.api.conftest import speech_wav, words_json
from tests.jobs.test_manager import _submit


def _drain(manager: JobManager) -> int:
    ran = 0
    while manager.queue.take():
        ran += 1
    return ran


def test_items_run_to_the_synchronous_bytes(manager: JobManager, runner: JobRunner,
                                            tiny_service: GestureService) -> None:
    job, _ = _submit(manager)
    assert _drain(manager) == 2
    done = manager.get("", job.id)
    assert done.status == "succeeded" and done.finished and done.started
    assert all(i.attempts == 1 and i.headers["X-Gesture-Seed"] == "3" for i in done.items)
    item, path = manager.result("", job.id, "a")
    sync = tiny_service.render_now(speech_wav(1.0, seed=0), words_json(3, 1.0), GestureOptions(format="json", seed=3))
    assert path.read_bytes() == sync.body
    _, silent = manager.result("", job.id, "b.json")  # the name with its suffix works too
    assert silent.read_bytes() == tiny_service.render_now(speech_wav(1.0, seed=1), None,
                                                          GestureOptions(format="json", seed=3)).body


def test_a_finished_item_never_runs_again(manager: JobManager, runner: JobRunner) -> None:
    job, _ = _submit(manager)
    _drain(manager)
    before = manager.get("", job.id)
    runner.run_item(job.id, "a")  # a duplicate message, e.g. from a reaper race
    assert manager.get("", job.id) == before


def test_an_item_with_a_live_lease_is_left_to_its_worker(manager: JobManager, runner: JobRunner) -> None:
    job, _ = _submit(manager, names=("a",))
    manager.store.update(job.id, lambda j: _hold(j, "other-worker", time.time() + 60))
    runner.run_item(job.id, "a")
    assert manager.get("", job.id).items[0].worker == "other-worker"


def _hold(job: Job, worker: str, until: float, attempts: int = 1) -> None:
    item = job.items[0]
    item.status, item.worker, item.lease_until, item.attempts, item.started = "running", worker, until, attempts, 1.0


def test_reaper_requeues_an_item_whose_worker_died(manager: JobManager, runner: JobRunner) -> None:
    job, _ = _submit(manager, names=("a",))
    _drain_without_running(manager)
    manager.store.update(job.id, lambda j: _hold(j, "dead-worker", time.time() - 1))  # its lease ran out
    runner.reap()
    assert manager.get("", job.id).items[0].status == "queued" and manager.queue.pending() == 1
    _drain(manager)
    item = manager.get("", job.id).items[0]
    assert (item.status, item.attempts) == ("succeeded", 2)


def _drain_without_running(manager: JobManager) -> None:
    while manager.queue.huey.dequeue() is not None:  # messages a killed worker had taken
        pass


def test_reaper_requeues_an_item_whose_message_was_lost(manager: JobManager, runner: JobRunner) -> None:
    job, _ = _submit(manager, names=("a",))
    _drain_without_running(manager)
    runner.reap()
    assert manager.queue.pending() == 0  # young job: its message may still be on the way
    runner.reap(now=time.time() + 2 * runner.lease)
    assert manager.queue.pending() == 1


def test_a_store_lost_as_an_item_finishes_leaves_it_to_the_reaper(manager: JobManager, runner: JobRunner,
                                                                  caplog: pytest.LogCaptureFixture,
                                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    """Redis gone between writing the result and recording it: a warning line, no traceback, and the item
    runs again once the store is back and its lease has run out."""
    job, _ = _submit(manager, names=("a",))
    update, result = manager.store.update, manager.files.result(job.id, "a.json")

    def store_gone_once_the_result_is_written(job_id: str, change):  # noqa: ANN001, ANN202
        if result.exists():
            raise JobsUnavailable("The job store (Redis, GESTURE_JOBS_URL) cannot be reached.")
        return update(job_id, change)

    with monkeypatch.context() as patch, caplog.at_level(logging.WARNING):
        patch.setattr(manager.store, "update", store_gone_once_the_result_is_written)
        _drain(manager)
    assert "left to the reaper" in caplog.text and not any(r.exc_info for r in caplog.records)
    assert manager.get("", job.id).items[0].status == "running"
    manager.store.update(job.id, lambda j: setattr(j.items[0], "lease_until", time.time() - 1))
    runner.reap()
    _drain(manager)
    item = manager.get("", job.id).items[0]
    assert (item.status, item.attempts) == ("succeeded", 2)


def test_an_item_that_keeps_killing_its_worker_fails(manager: JobManager, runner: JobRunner) -> None:
    job, _ = _submit(manager, names=("a",))
    _drain_without_running(manager)
    manager.store.update(job.id, lambda j: _hold(j, "dead", time.time() - 1, attempts=MAX_ATTEMPTS))
    runner.reap()
    _drain(manager)
    item = manager.get("", job.id).items[0]
    assert item.status == "failed" and item.error and item.error["code"] == "worker-lost"
    assert manager.get("", job.id).status == "failed"


def test_a_bad_item_fails_with_its_problem_and_the_others_succeed(manager: JobManager, runner: JobRunner) -> None:
    job, _ = _submit(manager)
    manager.files.transcript(job.id, "a").write_text('[{"word": "x", "start": 0.5, "end": 0.2}]')
    _drain(manager)
    done = manager.get("", job.id)
    a, b = done.items
    assert a.status == "failed" and a.error and a.error["code"] == "invalid-transcript" and a.error["status"] == 422
    assert b.status == "succeeded" and done.status == "failed" and done.counts()["succeeded"] == 1


def test_cancel_stops_a_running_item(manager: JobManager, runner: JobRunner, caplog: pytest.LogCaptureFixture) -> None:
    job, _ = _submit(manager, names=("a", "b"))
    manager.store.update(job.id, lambda j: setattr(j, "cancel_requested", True))
    with caplog.at_level(logging.WARNING):
        _drain(manager)
    assert manager.get("", job.id).status == "cancelled"
    assert not manager.files.result(job.id, "a.json").exists()
    assert not [r for r in caplog.records if r.levelno >= logging.WARNING]  # a queued item not to run is no fault


def test_shutdown_hands_a_running_item_back(manager: JobManager, tiny_service: GestureService) -> None:
    runner = JobRunner(manager, tiny_service, workers=0, lease_seconds=5.0, retention_seconds=3600.0)
    job, _ = _submit(manager, names=("a",))
    runner._stop.set()  # as stop() does, while the item runs
    assert manager.queue.take()
    item = manager.get("", job.id).items[0]
    assert (item.status, item.attempts, item.worker) == ("queued", 0, None)
    assert manager.queue.pending() == 1  # another worker takes it


def test_retention_expires_finished_jobs_with_their_files(manager: JobManager, runner: JobRunner) -> None:
    old, _ = _submit(manager, names=("a",))
    _drain(manager)
    active, _ = _submit(manager, names=("b",))
    runner.reap(now=time.time() + runner.retention + 1)
    assert manager.store.get(old.id) is None and not manager.files.folder(old.id).exists()
    assert manager.store.get(active.id) is not None and manager.files.folder(active.id).exists()


def test_deleting_a_running_job_drops_its_result(manager: JobManager, runner: JobRunner) -> None:
    job, _ = _submit(manager, names=("a",))
    original = runner.service

    class DeletingService:
        """Deletes the job while its item runs, as a client's DELETE would."""

        store = original.store

        def render_now(self, *args, **kwargs):  # type: ignore[no-untyped-def]
            manager.store.delete(job.id)
            return original.render_now(*args, **kwargs)

    runner.service = DeletingService()  # type: ignore[assignment]
    _drain(manager)
    assert not manager.files.folder(job.id).exists()


def test_a_delete_that_lands_while_the_result_is_written_is_no_error(manager: JobManager, runner: JobRunner,
                                                                   caplog: pytest.LogCaptureFixture,
                                                                   monkeypatch: pytest.MonkeyPatch) -> None:
    """The DELETE removes the job's folder between the result's write and its rename: one info line, no
    traceback, no item failed as an internal error, and no folder left behind."""
    import app.jobs.files

    job, _ = _submit(manager, names=("a",))
    rename = os.replace

    def deleted_meanwhile(source, target):  # noqa: ANN001, ANN202
        manager.delete("", job.id)  # the store record, then the folder with the temporary file in it
        return rename(source, target)

    with monkeypatch.context() as patch, caplog.at_level(logging.INFO):
        patch.setattr(app.jobs.files.os, "replace", deleted_meanwhile)
        _drain(manager)
    assert "job deleted while its item ran" in caplog.text
    assert not any(r.exc_info or r.levelno >= logging.ERROR for r in caplog.records)
    assert not manager.files.folder(job.id).exists()


def test_job_options_round_trip(manager: JobManager) -> None:
    job, _ = _submit(manager)
    assert replace(GestureOptions(**manager.get("", job.id).options), seed=9) == GestureOptions(format="json", seed=9)


def test_a_cancelled_job_whose_worker_died_finishes_and_expires(manager: JobManager, runner: JobRunner) -> None:
    job, _ = _submit(manager, names=("a", "b"))
    _drain_without_running(manager)
    manager.store.update(job.id, lambda j: _hold(j, "dead-worker", time.time() - 1))
    manager.cancel("", job.id)
    assert manager.get("", job.id).finished is None  # item a still looks like it runs
    runner.reap()
    done = manager.get("", job.id)
    assert [i.status for i in done.items] == ["cancelled", "cancelled"] and done.finished is not None
    runner.reap(now=time.time() + runner.retention + 1)
    assert manager.store.get(job.id) is None


def test_the_lease_is_renewed_through_a_long_step(manager: JobManager, tiny_service: GestureService) -> None:
    """A step longer than the lease (here 2 s against 0.6 s) does not make the reaper take the item away."""
    runner = JobRunner(manager, tiny_service, workers=0, lease_seconds=0.6, retention_seconds=3600.0)

    class SlowService:
        store = tiny_service.store

        def render_now(self, *args, **kwargs):  # type: ignore[no-untyped-def]
            for _ in range(8):
                time.sleep(0.25)
                runner.reap()  # the reaper runs meanwhile, as it does in its own thread
            return tiny_service.render_now(*args, **kwargs)

    runner.service = SlowService()  # type: ignore[assignment]
    job, _ = _submit(manager, names=("a",))
    assert manager.queue.take()
    item = manager.get("", job.id).items[0]
    assert (item.status, item.attempts) == ("succeeded", 1)
    assert manager.queue.pending() == 0  # never re-enqueued


def test_a_job_stored_but_not_enqueued_is_still_accepted(manager: JobManager, runner: JobRunner) -> None:
    def broken_put(job_id: str, item: str) -> None:
        raise ConnectionError("queue backend down")

    manager.queue.put = broken_put  # type: ignore[method-assign]
    job, created = _submit(manager, names=("a",))
    assert created and manager.store.get(job.id) is not None  # not an error: a retry would make a second job
    del manager.queue.put
    runner.reap(now=time.time() + 2 * runner.lease)  # the reaper finds the unqueued item
    _drain(manager)
    assert manager.get("", job.id).status == "succeeded"
