"""A crash loses nothing: kill -9 a server mid-job, and the item it was running finishes once elsewhere.

Runs the committed default bundle (its items take long enough to kill a worker mid-job) on real servers:
SQLite with a restart of the same process, and two replicas sharing a real redis-server and a data dir.
"""

from __future__ import annotations

import signal
import sys
import time
from pathlib import Path

import httpx
import pytest

from app.jobs.redis_store import RedisJobStore
from app.jobs.sqlite_store import SqliteJobStore
from app.jobs.store import JobStore
from tests.api.conftest import Server, speech_wav, words_json

ITEMS = 12
LONG = {3, 6, 9}  # 60-s clips: the kill lands while one of these runs, never just after it finished
LEASE = "2"


def _seconds(n: int) -> float:
    return 60.0 if n in LONG else 10.0


def _files() -> list:
    files = [("audio", (f"clip{n:02d}.wav", speech_wav(_seconds(n), seed=n), "audio/wav")) for n in range(ITEMS)]
    files += [("transcript", (f"clip{n:02d}.json", words_json(20, _seconds(n)), "application/json"))
              for n in range(0, ITEMS, 2)]
    return files


def _serve(data: Path, **env: str) -> Server:
    srv = Server([sys.executable, "-m", "app", "--port", "{port}"],
                 {"GESTURE_DATA_DIR": str(data), "GESTURE_JOB_LEASE_SECONDS": LEASE, "GESTURE_JOB_WORKERS": "1",
                  **env})
    srv.wait_ready(timeout=60)
    return srv


def _kill_mid_job(srv: Server, job_id: str, store: JobStore) -> tuple[dict, set[str]]:
    """SIGKILL the server once some items have succeeded and a long one is running on it.

    Returns the job as the kill left it and the items that were running on the dead server then.
    """
    long_names = {f"clip{n:02d}" for n in LONG}
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        doc = store.get(job_id)
        assert doc is not None
        mine = {i.name for i in doc.items if i.status == "running" and f":{srv.process.pid}:" in (i.worker or "")}
        if doc.counts()["succeeded"] >= 2 and mine & long_names:
            srv.process.send_signal(signal.SIGKILL)
            srv.process.wait(10)
            after = store.get(job_id)
            assert after is not None
            killed = {i.name for i in after.items if i.status == "running" and f":{srv.process.pid}:" in (i.worker or "")}
            assert killed, "no item was left running by the killed server"
            return after.to_dict(), killed
        time.sleep(0.005)
    raise AssertionError("the job finished before it could be interrupted")


def _wait(url: str, job_id: str, timeout: float = 90.0) -> dict:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        job = httpx.get(f"{url}/v1/jobs/{job_id}").json()
        if job["status"] not in ("queued", "running"):
            return job
        time.sleep(0.1)
    raise AssertionError(f"job not finished after {timeout} s: {job['counts']}")


def _check_finished_once(before: dict, killed: set[str], after: dict, url: str) -> None:
    """Every item succeeded; those done before the kill were not run again; the killed ones ran twice;
    every result equals /v1/gestures with the same seed."""
    assert after["status"] == "succeeded", after
    previous = {i["name"]: i for i in before["items"]}
    for item in after["items"]:
        earlier = previous[item["name"]]
        if earlier["status"] == "succeeded":
            assert (item["attempts"], item["finished"]) == (1, earlier["finished"])  # not run again
        if item["name"] in killed:
            assert item["attempts"] == 2  # taken up again after its worker died
    with httpx.Client(base_url=url, timeout=60) as client:
        for n, item in enumerate(after["items"]):
            files = {"audio": ("x.wav", speech_wav(_seconds(n), seed=n), "audio/wav")}
            if n % 2 == 0:
                files["transcript"] = ("x.json", words_json(20, _seconds(n)), "application/json")
            sync = client.post("/v1/gestures", params={"seed": 5}, files=files)
            assert client.get(item["result"]).content == sync.content, item["name"]


@pytest.mark.slow
def test_jobs_survive_kill_9_and_restart_on_sqlite(tmp_path: Path) -> None:
    srv = _serve(tmp_path)
    try:
        job = httpx.post(f"{srv.url}/v1/jobs", params={"seed": 5}, files=_files(), timeout=60).json()
        before, killed = _kill_mid_job(srv, job["id"], SqliteJobStore(tmp_path / "jobs.sqlite3"))
    finally:
        srv.stop()
    assert sum(i["status"] == "succeeded" for i in before["items"]) < ITEMS
    restarted = _serve(tmp_path)  # the same data directory: the lease runs out, the reaper requeues
    try:
        after = _wait(restarted.url, job["id"])
        _check_finished_once(before, killed, after, restarted.url)
        assert not list((tmp_path / "jobs" / job["id"] / "results").glob(".*partial"))
    finally:
        restarted.stop()


@pytest.mark.slow
def test_jobs_of_a_killed_replica_are_finished_by_the_other_on_redis(tmp_path: Path, redis_url: str) -> None:
    import redis

    redis.Redis.from_url(redis_url).flushdb()
    first = _serve(tmp_path, GESTURE_JOBS_URL=redis_url)
    second = _serve(tmp_path, GESTURE_JOBS_URL=redis_url)
    try:
        job = httpx.post(f"{first.url}/v1/jobs", params={"seed": 5}, files=_files(), timeout=60).json()
        assert httpx.get(f"{second.url}/v1/jobs/{job['id']}").json()["id"] == job["id"]  # one shared store
        store = RedisJobStore(redis_url)
        before, killed = _kill_mid_job(first, job["id"], store)
        after = _wait(second.url, job["id"])
        _check_finished_once(before, killed, after, second.url)
        finished = store.get(job["id"])
        assert finished is not None
        for name in killed:  # the dead replica's items were finished by the live one
            assert f":{second.process.pid}:" in (finished.item(name).worker or "")  # type: ignore[union-attr]
    finally:
        first.stop()
        second.stop()


def test_an_api_only_replica_and_a_worker_process_share_the_work(tmp_path: Path, model_store: Path) -> None:
    """GESTURE_JOB_WORKERS=0 accepts and reports; `python -m app worker` on the same data dir runs the items."""
    common = {"GESTURE_DATA_DIR": str(tmp_path), "GESTURE_MODEL_STORE": str(model_store),
              "GESTURE_DEFAULT_MODEL": "tiny"}
    api = Server([sys.executable, "-m", "app", "--port", "{port}"], common | {"GESTURE_JOB_WORKERS": "0"})
    api.wait_ready()
    worker = None
    try:
        files = [("audio", ("a.wav", speech_wav(1.0), "audio/wav")), ("audio", ("b.wav", speech_wav(1.0, seed=1)))]
        job = httpx.post(f"{api.url}/v1/jobs", params={"seed": 2}, files=files).json()
        time.sleep(0.5)
        assert httpx.get(f"{api.url}/v1/jobs/{job['id']}").json()["status"] == "queued"  # nobody runs it here
        worker = Server([sys.executable, "-m", "app", "worker"], common)
        done = _wait(api.url, job["id"], timeout=60)
        assert done["status"] == "succeeded"
        assert httpx.get(f"{api.url}/v1/jobs/{job['id']}/items/a").text.startswith("HIERARCHY")
    finally:
        api.stop()
        if worker is not None:
            code, log = worker.stop()
            assert "job workers started" in log and "Traceback" not in log
