"""Under load: a full queue gives 503 + Retry-After at once, while health, readiness and metrics still answer.

The model is gated (its generator waits on an Event) so the test controls exactly when work finishes; the
app runs in a real uvicorn server in a thread so requests are truly concurrent.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest

from app.settings import Settings
from tests.api.load_helpers import ThreadServer


@pytest.fixture
def gated(model_store: Path, tmp_path: Path) -> Iterator[tuple[ThreadServer, threading.Event, threading.Event]]:
    """One worker, no queue; the model blocks after its first frame until ``release`` is set."""
    settings = Settings(model_store=model_store, default_model="tiny", workers=1, queue_size=0, data_dir=tmp_path,
                        retry_after_seconds=3)
    with ThreadServer(settings) as srv:
        model = srv.app.state.runtime.store.get("tiny")
        original = model.generate
        started, release = threading.Event(), threading.Event()

        def generate(speech, seed, **options):  # noqa: ANN001, ANN003, ANN202 - the model's signature
            for i, frame in enumerate(original(speech, seed, **(options | {"block": 1}))):  # one frame a block
                if i == 1:
                    started.set()
                    release.wait(20)
                yield frame

        model.generate = generate
        try:
            yield srv, started, release
        finally:
            release.set()


def test_load_full_queue_is_503_with_retry_after_and_health_answers(gated, wav_2s: bytes) -> None:
    srv, started, release = gated
    results: dict[str, httpx.Response] = {}

    def first() -> None:
        results["first"] = httpx.post(srv.url + "/v1/gestures", files={"audio": ("s.wav", wav_2s)},
                                      params={"format": "json", "seed": 1}, timeout=30)

    worker = threading.Thread(target=first)
    worker.start()
    assert started.wait(10)
    with httpx.Client(base_url=srv.url, timeout=2) as client:
        busy = client.post("/v1/gestures", files={"audio": ("s.wav", wav_2s)})
        assert busy.status_code == 503
        assert busy.headers["Retry-After"] == "3"
        assert busy.headers["content-type"] == "application/problem+json"
        assert busy.json()["code"] == "busy"
        # Each of these would time out (2 s) if it queued behind the held worker.
        assert client.get("/health/live").status_code == 200
        assert client.get("/health/ready").json()["admitted"] == 1
        assert client.get("/v2/health/ready").json() == {"ready": True}
        metrics = client.get("/metrics").text
        assert "gesture_inference_running 1.0" in metrics
        assert "gesture_inference_rejected_total 1.0" in metrics
    release.set()
    worker.join(20)
    assert results["first"].status_code == 200
    assert len(results["first"].json()["frames"]) == 40


def test_load_stream_sends_first_frame_before_last_is_computed(gated, wav_2s: bytes) -> None:
    """The generator is blocked after frame 1: receiving frames proves they left before the rest exist."""
    srv, started, release = gated
    with httpx.stream("POST", srv.url + "/v1/gestures", files={"audio": ("s.wav", wav_2s)},
                      params={"format": "jsonl", "seed": 1}, timeout=30) as response:
        lines = response.iter_lines()
        header = next(lines)
        frame0 = next(lines)
        assert '"type":"header"' in header and '"index":0' in frame0
        assert started.wait(5) and not release.is_set()  # the model is held mid-utterance
        release.set()
        rest = [line for line in lines if line]
    assert '"type":"end"' in rest[-1] and len(rest) == 40


def test_load_graceful_shutdown_lets_inflight_request_finish(gated, wav_2s: bytes) -> None:
    srv, started, release = gated
    results: dict[str, httpx.Response] = {}

    def request() -> None:
        results["r"] = httpx.post(srv.url + "/v1/gestures", files={"audio": ("s.wav", wav_2s)},
                                  params={"format": "json"}, timeout=30)

    worker = threading.Thread(target=request)
    worker.start()
    assert started.wait(10)
    srv.server.should_exit = True  # what SIGTERM does
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline:  # shutdown has begun once the listener refuses new connections
        try:
            httpx.get(srv.url + "/health/live", timeout=1)
        except httpx.TransportError:
            break
        time.sleep(0.05)
    else:
        pytest.fail("the server kept accepting connections after shutdown began")
    assert worker.is_alive()  # ...while the request in flight is still held
    release.set()
    worker.join(20)
    assert results["r"].status_code == 200
    assert len(results["r"].json()["frames"]) == 40
