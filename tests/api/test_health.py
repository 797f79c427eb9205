"""Health, readiness (with its reasons), the OIP aliases, /v1/models and /metrics."""

from __future__ import annotations

from pathlib import Path

import httpx

from tests.api.conftest import AppFactory, speech_wav


def test_health_live_and_ready(http: httpx.Client) -> None:
    assert http.get("/health/live").json() == {"status": "live"}
    ready = http.get("/health/ready").json()
    assert ready["status"] == "ready" and ready["default_model"] == "tiny"
    states = {m["name"]: m["state"] for m in ready["models"]}
    assert states == {"broken": "failed", "tiny": "ready", "tiny-b": "ready"}
    assert http.get("/v2/health/live").json() == {"live": True}
    assert http.get("/v2/health/ready").json() == {"ready": True}


def test_health_not_ready_when_default_fails_says_why(make_client: AppFactory) -> None:
    client = make_client(default_model="broken")
    response = client.get("/health/ready")
    assert response.status_code == 503
    assert response.headers["content-type"] == "application/problem+json"
    assert "broken" in response.json()["detail"] and "sha256" in response.json()["detail"]
    assert client.get("/v2/health/ready").json()["ready"] is False
    assert client.get("/health/live").status_code == 200


def test_health_not_ready_on_empty_store(make_client: AppFactory, tmp_path: Path) -> None:
    client = make_client(model_store=tmp_path, default_model=None)
    response = client.get("/health/ready")
    assert response.status_code == 503 and str(tmp_path) in response.json()["detail"]
    work = client.post("/v1/gestures", files={"audio": ("a.wav", speech_wav(1.0))})
    assert work.status_code == 503 and work.json()["code"] == "model-not-ready"  # not the client's fault
    assert str(tmp_path) in work.json()["detail"]


def test_models_list_and_detail(http: httpx.Client) -> None:
    listing = http.get("/v1/models").json()
    assert listing["default"] == "tiny"
    broken = next(m for m in listing["models"] if m["name"] == "broken")
    assert broken["state"] == "failed" and "skeleton.bvh" in broken["error"]
    detail = http.get("/v1/models/tiny-b").json()
    assert detail["version"] == "2.0.0" and detail["manifest"]["name"] == "tiny-b"
    assert len(detail["joints"]) == 15
    missing = http.get("/v1/models/none")
    assert missing.status_code == 404 and missing.json()["code"] == "model-not-found"


def test_metrics_counts_routes_latency_and_frames(http: httpx.Client, wav_2s: bytes) -> None:
    http.post("/v1/gestures", files={"audio": ("s.wav", wav_2s)}, params={"seed": 1})
    http.get("/v1/models/tiny")
    response = http.get("/metrics")
    assert response.headers["content-type"].startswith("text/plain")
    text = response.text
    assert 'gesture_http_requests_total{method="POST",route="/v1/gestures",status="200"}' in text
    assert 'route="/v1/models/{name}"' in text  # the template, not the path
    assert "gesture_http_request_duration_seconds_bucket" in text
    assert 'gesture_frames_generated_total{model="tiny"}' in text
    assert "gesture_inference_queued" in text and "gesture_models_failed 1.0" in text


def test_metrics_registry_is_per_app(make_client: AppFactory) -> None:
    a, b = make_client(), make_client()
    a.get("/health/live")
    assert 'route="/health/live"' in a.get("/metrics").text
    assert 'route="/health/live"' not in b.get("/metrics").text  # b served nothing but this scrape
    assert a.app.state.runtime.metrics.registry is not b.app.state.runtime.metrics.registry
