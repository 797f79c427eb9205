"""Both job stores (SQLite file, real Redis) against one contract: documents, atomic updates, index, keys."""

from __future__ import annotations

import threading

from app.jobs.models import Item, Job
from app.jobs.store import JobStore


def _job(job_id: str = "a" * 32, owner: str = "", created: float = 100.0, items: int = 2) -> Job:
    return Job(id=job_id, owner=owner, options={"format": "bvh"}, created=created,
               items=[Item(name=f"i{n}", seed=n, duration=1.0, has_transcript=False) for n in range(items)])


def test_store_round_trips_a_job(store: JobStore) -> None:
    job = _job()
    store.insert(job)
    assert store.get(job.id) == job
    assert store.get("b" * 32) is None


def test_store_update_changes_document_and_index(store: JobStore) -> None:
    store.insert(_job())

    def finish(job: Job) -> int:
        for item in job.items:
            item.status = "succeeded"
        job.touch_times(200.0)
        return len(job.items)

    outcome = store.update("a" * 32, finish)
    assert outcome is not None and outcome[1] == 2
    assert store.get("a" * 32).status == "succeeded"  # type: ignore[union-attr]
    [row] = store.index()
    assert (row.status, row.finished) == ("succeeded", 200.0)
    assert store.update("c" * 32, finish) is None


def test_store_updates_are_atomic_under_contention(store: JobStore) -> None:
    """Eight threads each add one attempt 25 times: no increment is lost."""
    store.insert(_job(items=1))

    def bump(job: Job) -> None:
        job.items[0].attempts += 1

    threads = [threading.Thread(target=lambda: [store.update("a" * 32, bump) for _ in range(25)]) for _ in range(8)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    assert store.get("a" * 32).items[0].attempts == 200  # type: ignore[union-attr]


def test_store_insert_keeps_to_the_active_limit_under_contention(store: JobStore) -> None:
    """Twenty submissions at once against a limit of three: three are added, whatever the interleaving;
    finished jobs do not count."""
    done = _job("f" * 32)
    for item in done.items:
        item.status = "succeeded"
    assert store.insert(done, max_active=1)
    results: list[bool] = []
    threads = [threading.Thread(target=lambda n=n: results.append(store.insert(_job(f"{n:032d}"), max_active=3)))
               for n in range(20)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    assert results.count(True) == 3 and len(store.index()) == 4
    assert store.insert(_job("e" * 32))  # no limit given: added


def test_store_index_is_newest_first_and_delete_removes(store: JobStore) -> None:
    store.insert(_job("1" * 32, created=1.0))
    store.insert(_job("2" * 32, created=3.0, owner="k"))
    store.insert(_job("3" * 32, created=2.0))
    assert [row.id[0] for row in store.index()] == ["2", "3", "1"]
    assert [j.id[0] for j in store.get_many(["3" * 32, "9" * 32, "1" * 32])] == ["3", "1"]
    store.delete("3" * 32)
    assert [row.id[0] for row in store.index()] == ["2", "1"]
    assert store.get("3" * 32) is None


def test_store_idempotency_keys(store: JobStore) -> None:
    assert store.claim_key("o", "k", "fp1", now=10.0, stale_after=60.0) is None  # this request holds it
    pending = store.claim_key("o", "k", "fp1", now=11.0, stale_after=60.0)
    assert pending is not None and pending.job_id is None  # another request is still being accepted
    assert store.claim_key("other-owner", "k", "fp1", now=11.0, stale_after=60.0) is None  # keys are per owner
    store.bind_key("o", "k", "a" * 32)
    bound = store.claim_key("o", "k", "fp2", now=12.0, stale_after=60.0)
    assert bound is not None and (bound.fingerprint, bound.job_id) == ("fp1", "a" * 32)
    store.drop_key("o", "k")
    assert store.claim_key("o", "k", "fp3", now=13.0, stale_after=60.0) is None


def test_store_stale_reservation_is_taken_over(store: JobStore) -> None:
    """A request that died while being accepted does not block its key for ever."""
    assert store.claim_key("o", "k", "fp", now=0.0, stale_after=60.0) is None
    assert store.claim_key("o", "k", "fp", now=30.0, stale_after=60.0) is not None
    assert store.claim_key("o", "k", "fp", now=61.0, stale_after=60.0) is None


def test_a_document_written_by_a_newer_replica_is_read() -> None:
    """Replicas share Redis during a rolling update: fields this version does not know are skipped, not a crash."""
    doc = _job().to_dict()
    doc["priority"] = 3
    doc["items"][0]["gpu"] = "a100"
    assert Job.from_dict(doc) == _job()
