"""openapi/openapi.json is generated from the app; this test fails when the two drift apart."""

from __future__ import annotations

import json
from pathlib import Path

from app.__main__ import openapi_text

COMMITTED = Path(__file__).resolve().parents[2] / "openapi" / "openapi.json"


def test_openapi_committed_file_matches_app() -> None:
    assert COMMITTED.read_text(encoding="utf-8") == openapi_text(), (
        "openapi/openapi.json is stale: regenerate it with `python -m app --write-openapi openapi/openapi.json`"
    )


def test_openapi_documents_inputs_media_types_and_problems() -> None:
    spec = json.loads(openapi_text())
    post = spec["paths"]["/v1/gestures"]["post"]
    form = post["requestBody"]["content"]["multipart/form-data"]["schema"]
    assert form["required"] == ["audio"] and {"audio", "transcript"} <= set(form["properties"])
    ok = post["responses"]["200"]["content"]
    assert {"text/plain", "application/json", "application/x-ndjson", "text/event-stream"} <= set(ok)
    for status in ("413", "422", "503"):
        assert list(post["responses"][status]["content"]) == ["application/problem+json"]
    assert {"Problem", "GestureMotion"} <= set(spec["components"]["schemas"])
    ids = [op["operationId"] for path in spec["paths"].values() for op in path.values()]
    assert len(ids) == len(set(ids)) and "createGestures" in ids
    # every route that reads a body may be busy (503) and drops a stalled body (408)
    for path in ("/v1/gestures", "/v1/transcripts", "/v1/jobs"):
        assert {"408", "413", "415", "503"} <= set(spec["paths"][path]["post"]["responses"]), path


def test_openapi_document_is_valid() -> None:
    """openapi-spec-validator accepts the committed document (a media type has no description, for one)."""
    from openapi_spec_validator import validate

    validate(json.loads(COMMITTED.read_text(encoding="utf-8")))


def test_openapi_documents_the_jobs_api() -> None:
    spec = json.loads(openapi_text())
    ids = {op["operationId"] for path in spec["paths"].values() for op in path.values()}
    assert {"createJob", "listJobs", "getJob", "cancelJob", "deleteJob", "getJobItem", "getJobResults"} <= ids
    post = spec["paths"]["/v1/jobs"]["post"]
    assert set(post["responses"]["202"]["headers"]) == {"Location", "Retry-After"}
    assert {"409", "413", "422", "503"} <= set(post["responses"])
