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


def test_health_not_ready_when_default_fails_says_why(make_client: AppFactory, model_store: Path) -> None:
    client = make_client(default_model="broken")
    response = client.get("/health/ready")
    assert response.status_code == 503
    assert response.headers["content-type"] == "application/problem+json"
    assert "Retry-After" not in response.headers  # a failed bundle is not ready in a second
    body = response.text
    assert "broken" in response.json()["detail"] and "GET /v1/models" in response.json()["detail"]
    assert str(model_store) not in body and "sha256" not in body  # the open endpoint leaks no paths or errors
    assert "sha256" in client.get("/v1/models").text  # the details are where they belong
    assert client.get("/v2/health/ready").json()["ready"] is False
    assert client.get("/health/live").status_code == 200


def test_health_not_ready_on_empty_store(make_client: AppFactory, tmp_path: Path) -> None:
    client = make_client(model_store=tmp_path, default_model=None)
    response = client.get("/health/ready")
    assert response.status_code == 503 and "GESTURE_MODEL_STORE" in response.json()["detail"]
    assert str(tmp_path) not in response.text
    oip = client.get("/v2/health/ready")
    assert oip.status_code == 503 and oip.json()["error"] == oip.json()["detail"] and oip.json()["ready"] is False
    work = client.post("/v1/gestures", files={"audio": ("a.wav", speech_wav(1.0))})
    assert work.status_code == 503 and work.json()["code"] == "model-not-ready"  # not the client's fault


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


def test_health_and_metrics_answer_head(http: httpx.Client) -> None:
    for path in ("/health/live", "/health/ready", "/v2/health/live", "/v2/health/ready", "/metrics"):
        response = http.head(path)
        assert response.status_code == 200 and response.content == b"", path


def test_oip_model_ready(http: httpx.Client) -> None:
    assert http.get("/v2/models/tiny/ready").json() == {"name": "tiny", "ready": True}
    broken = http.get("/v2/models/broken/ready")
    assert broken.status_code == 503 and "Retry-After" not in broken.headers and "sha256" not in broken.text
    assert http.get("/v2/models/nope/ready").status_code == 404


def test_oip_version_paths_and_error_bodies(http: httpx.Client) -> None:
    """OIP clients address a model at a version and read {"error"}; the problem carries both."""
    version = http.get("/v1/models/tiny").json()["version"]
    assert http.get(f"/v2/models/tiny/versions/{version}/ready").json() == {"name": "tiny", "ready": True}
    assert http.get(f"/v2/models/tiny/versions/{version}").json() == http.get("/v2/models/tiny").json()
    for path in ("/v2/models/tiny/versions/9.9.9/ready", "/v2/models/tiny/versions/9.9.9", "/v2/models/nope",
                 "/v2/repository/index", "/v2/models/tiny/infer"):  # routes this service does not have
        missing = http.get(path)
        body = missing.json()
        assert missing.status_code == 404 and body["error"] == body["detail"], path
    assert f"served at version {version}, not '9.9.9'" in http.get("/v2/models/tiny/versions/9.9.9").json()["error"]
    broken = http.get("/v2/models/broken/versions/1.0.0/ready").json()
    assert broken["status"] == 503 and broken["error"] == broken["detail"]
    wrong_method = http.post("/v2/health/ready").json()
    assert wrong_method["status"] == 405 and wrong_method["error"] == wrong_method["detail"]
    assert "error" not in http.get("/v1/models/nope").json()  # the member is the v2 protocol's, not the API's


def test_metrics_labels_come_from_fixed_sets(http: httpx.Client) -> None:
    for n in range(20):
        refused = http.request(f"BREW{n}", "/v1/models")  # not an HTTP method: the parser refuses it
        assert refused.status_code == 400 and refused.json()["code"] == "bad-http"
        http.get(f"/no/such/path/{n}")
    for method in ("PROPFIND", "PURGE", "MKCOL"):  # real HTTP methods outside the service's set
        assert http.request(method, "/v1/models").status_code == 405
    http.get("/docs")
    text = http.get("/metrics").text
    assert "BREW" not in text and "PROPFIND" not in text and 'method="other"' in text
    assert "/no/such/path" not in text and 'route="unmatched"' in text
    assert 'route="/docs"' in text


def test_metrics_process_series_and_no_created(http: httpx.Client) -> None:
    text = http.get("/metrics").text
    assert "process_resident_memory_bytes" in text and "process_cpu_seconds_total" in text
    assert "_created" not in text


def test_store_refuses_links_out_of_the_store(tmp_path: Path, make_client: AppFactory) -> None:
    from tests.fixtures.tiny_bundle import build_tiny_bundle

    store, outside = tmp_path / "store", tmp_path / "outside"
    build_tiny_bundle(store, "tiny")
    linked = build_tiny_bundle(outside, "elsewhere")
    (store / "elsewhere").symlink_to(linked, target_is_directory=True)  # a whole bundle linked in
    secret = tmp_path / "secret.txt"
    secret.write_text("not for clients")
    (store / "tiny" / "notes.txt").symlink_to(secret)  # a file inside a bundle linking out
    client = make_client(model_store=store, default_model="tiny")
    models = {m["name"]: m for m in client.get("/v1/models").json()["models"]}
    assert models["elsewhere"]["state"] == "failed" and "out of the model store" in models["elsewhere"]["error"]
    assert models["tiny"]["state"] == "failed" and "notes.txt" in models["tiny"]["error"]
    ready = client.get("/health/ready")
    assert ready.status_code == 503 and "failed its checks" in ready.json()["detail"]


def test_oip_server_and_model_metadata(http: httpx.Client) -> None:
    from app import __version__

    assert http.get("/v2").json() == {"name": "speech-gesture-gan", "version": __version__, "extensions": []}
    tiny = http.get("/v2/models/tiny").json()
    assert tiny["name"] == "tiny" and tiny["platform"] == "onnxruntime_onnx" and len(tiny["versions"]) == 1
    assert [t["name"] for t in tiny["inputs"]] == ["audio", "transcript"]
    assert tiny["outputs"] == [{"name": "poses", "datatype": "FP32", "shape": [-1, 45]}]
    assert http.get("/v2/models/broken").status_code == 503 and http.get("/v2/models/nope").status_code == 404
