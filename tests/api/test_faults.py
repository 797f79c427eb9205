"""Faults: a worker that raises, SIGTERM while requests and streams run, a broken or missing store at start."""

from __future__ import annotations

import json
import signal
import sys
import threading
import time
from pathlib import Path

import httpx
import pytest

from app.settings import Settings
from tests.api.conftest import REPO, SERVER_ENV, Server, speech_wav
from tests.api.load_helpers import ThreadServer
from tests.api.test_errors import assert_problem
from tests.fixtures.tiny_bundle import build_tiny_bundle


def test_a_worker_raising_fails_that_request_only(model_store: Path, tmp_path: Path) -> None:
    settings = Settings(model_store=model_store, default_model="tiny", data_dir=tmp_path)
    with ThreadServer(settings) as srv:
        model = srv.app.state.runtime.store.get("tiny-b")

        def broken(speech, seed):  # noqa: ANN001, ANN202 - a bug deep in inference
            yield from ()
            raise RuntimeError("simulated fault in the generator")

        model.generate = broken
        wav = speech_wav(1.0)
        failed = httpx.post(srv.url + "/v1/gestures", files={"audio": ("s.wav", wav)}, params={"model": "tiny-b"})
        body = assert_problem(failed, 500, "internal-error")
        assert "simulated" not in body["detail"]  # no internals to the client
        streamed = httpx.post(srv.url + "/v1/gestures", files={"audio": ("s.wav", wav)},
                              params={"model": "tiny-b", "format": "jsonl"})
        *_, last = [json.loads(line) for line in streamed.text.splitlines()]
        assert streamed.status_code == 200 and last["type"] == "error" and last["status"] == 500  # said, not cut
        ok = httpx.post(srv.url + "/v1/gestures", files={"audio": ("s.wav", wav)}, params={"seed": 1})
        assert ok.status_code == 200  # the other model, the same workers
        assert srv.app.state.runtime.pool.admitted == 0


def _admitted(url: str) -> float:
    """Inference work running or queued, from /metrics."""
    text = httpx.get(url + "/metrics", timeout=5).text
    return sum(float(line.split()[-1]) for line in text.splitlines()
               if line.startswith(("gesture_inference_running ", "gesture_inference_queued ")))


def test_sigterm_lets_running_requests_and_streams_finish(tmp_path: Path) -> None:
    """The default bundle on 40 s of speech: a stream and a BVH request in flight when SIGTERM arrives."""
    srv = Server([sys.executable, "-m", "app", "--port", "{port}"],
                 SERVER_ENV | {"GESTURE_DATA_DIR": str(tmp_path)}, cwd=REPO)
    srv.wait_ready(timeout=60)
    wav = speech_wav(40.0)
    outcome: dict[str, object] = {}

    def whole() -> None:
        outcome["bvh"] = httpx.post(srv.url + "/v1/gestures", files={"audio": ("s.wav", wav)}, timeout=60)

    lines: list[dict] = []
    with httpx.Client(timeout=60) as client, client.stream(
            "POST", srv.url + "/v1/gestures", files={"audio": ("s.wav", wav)}, params={"format": "jsonl"}) as stream:
        worker = threading.Thread(target=whole)
        worker.start()
        lines_iter = stream.iter_lines()
        lines.append(json.loads(next(lines_iter)))  # the stream has started
        deadline = time.monotonic() + 10  # and the BVH request has been admitted too (running or queued)
        while time.monotonic() < deadline and _admitted(srv.url) < 2:
            time.sleep(0.005)
        srv.process.send_signal(signal.SIGTERM)
        lines += [json.loads(line) for line in lines_iter if line]
    worker.join(60)
    code = srv.process.wait(40)  # it stops by itself once the work in flight is done
    log = srv.logs()
    assert lines[0]["type"] == "header" and lines[-1]["type"] in ("end", "error")
    if lines[-1]["type"] == "end":
        assert lines[-1]["frame_count"] == len(lines) - 2 == 800
    bvh = outcome["bvh"]
    assert isinstance(bvh, httpx.Response) and bvh.status_code in (200, 503)
    assert code in (0, -signal.SIGTERM)  # uvicorn re-raises the signal once it has shut down cleanly
    assert "Traceback" not in log


def test_a_corrupt_or_missing_store_is_not_ready_and_does_not_crash(tmp_path: Path) -> None:
    store = tmp_path / "store"
    bundle = build_tiny_bundle(store, "only")
    (bundle / "pose_decoder.onnx").write_bytes(b"not an onnx graph")  # corrupted after export
    for folder in (store, tmp_path / "missing"):
        srv = Server([sys.executable, "-m", "app", "--port", "{port}", "--model-store", str(folder)],
                     SERVER_ENV | {"GESTURE_DATA_DIR": str(tmp_path / "data")})
        try:
            srv.wait_ready(path="/health/live")
            deadline = time.monotonic() + 20
            while (ready := httpx.get(srv.url + "/health/ready")).json().get("detail", "").endswith("loading."):
                assert time.monotonic() < deadline
                time.sleep(0.05)
            assert ready.status_code == 503 and "Retry-After" not in ready.headers
            # An open endpoint: no store paths and no ONNX Runtime error text (those are in the log).
            for text in (ready.text, httpx.get(srv.url + "/v2/models/only/ready").text):
                assert str(tmp_path) not in text and "onnx" not in text.lower() and "protobuf" not in text.lower()
            time.sleep(0.5)
            assert srv.process.poll() is None and httpx.get(srv.url + "/health/live").status_code == 200
        finally:
            _, log = srv.stop()
        records = [json.loads(line) for line in log.splitlines() if line.strip()]
        if folder == store:
            [failed] = [r for r in records if r.get("message") == "bundle not served"]
            assert failed["bundle"] == "only" and "pose_decoder.onnx" in failed["error"]
        else:  # the log says the folder is not there, not only that it holds no bundle
            [empty] = [r for r in records if r.get("message") == "no bundle in the model store"]
            assert empty["problem"] == "no such folder" and empty["model_store"] == str(folder)
        assert any(r.get("message") == "readiness" and r.get("ready") is False for r in records)


def _disk_full(*_: object) -> None:
    """A write as it fails on a full disk: the kernel's own ENOSPC, from /dev/full."""
    with open("/dev/full", "wb") as full:
        full.write(b"x")
        full.flush()


def test_a_full_disk_is_a_503_to_retry_and_fails_items_with_that_reason(make_client, monkeypatch) -> None:  # noqa: ANN001
    from app.jobs import manager as job_manager
    from tests.api.test_jobs import job_files, wait_for

    client = make_client(job_workers=1)
    with monkeypatch.context() as patch:  # the upload cannot be copied into the data directory
        patch.setattr(job_manager, "_copy", _disk_full)
        refused = client.post("/v1/jobs", files=job_files())
    body = assert_problem(refused, 503, "storage-full")
    assert refused.headers["Retry-After"] == "30" and "GESTURE_DATA_DIR" in body["detail"]
    assert client.get("/v1/jobs").json()["total"] == 0  # nothing half-stored
    with monkeypatch.context() as patch:  # the upload cannot be spooled: the temporary directory is full
        import app.api.jobs

        patch.setattr(app.api.jobs.tempfile, "SpooledTemporaryFile", lambda max_size: open("/dev/full", "w+b"))  # noqa: SIM115
        refused = client.post("/v1/jobs", files=job_files())
    body = assert_problem(refused, 503, "storage-full")
    assert "temporary directory (TMPDIR)" in body["detail"] and "GESTURE_DATA_DIR" not in body["detail"]
    runtime = client.app.state.runtime
    with monkeypatch.context() as patch:  # accepted, but the results find the disk full
        patch.setattr(runtime.jobs.files, "write_atomic", _disk_full)
        job = wait_for(client, client.post("/v1/jobs", files=job_files()).json()["id"])
    assert job["status"] == "failed"
    for item in job["items"]:
        assert item["error"]["code"] == "storage-full" and "data directory is full" in item["error"]["detail"]
    assert client.post("/v1/gestures", files={"audio": ("s.wav", speech_wav(1.0))}).status_code == 200


def test_storage_full_knows_a_full_file_system_and_a_full_database(tmp_path: Path) -> None:
    import errno
    import sqlite3

    from app.errors import storage_full

    with pytest.raises(OSError) as raised:
        _disk_full()
    assert raised.value.errno == errno.ENOSPC and storage_full(raised.value) is not None
    db = sqlite3.connect(tmp_path / "small.sqlite3")
    db.execute("PRAGMA max_page_count = 2")  # SQLite's own "database or disk is full", as on a full disk
    db.execute("CREATE TABLE t (blob BLOB)")
    try:
        db.execute("INSERT INTO t VALUES (?)", (b"x" * 100_000,))
    except sqlite3.OperationalError as exc:
        assert storage_full(exc) is not None
    else:
        raise AssertionError("SQLite took 100 KB into 2 pages")
    assert storage_full(OSError(errno.EACCES, "Permission denied")) is None
    assert storage_full(sqlite3.OperationalError("no such table: jobs")) is None
