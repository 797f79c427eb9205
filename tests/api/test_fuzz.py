"""OpenAPI-driven fuzzing with schemathesis against a real server (API keys on), positive and negative data:
no 5xx, every response matches the documented status codes, media types, headers and schemas, invalid data
is refused, and nothing is served without the key. Only "schema-valid data is accepted" is left out: a
well-formed multipart body whose 'audio' is a PNG is valid to the schema and rightly a 422."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from tests.api.conftest import REPO, SERVER_ENV, Server
from tests.fixtures.tiny_bundle import build_tiny_bundle

pytest.importorskip("schemathesis")


@pytest.mark.slow
def test_openapi_fuzz_finds_no_server_error_and_no_schema_violation(tmp_path: Path) -> None:
    build_tiny_bundle(tmp_path / "store", "tiny")  # only healthy bundles: a failed one's 503 is not a fault
    srv = Server([sys.executable, "-m", "app", "--port", "{port}", "--model-store", str(tmp_path / "store")],
                 SERVER_ENV | {"GESTURE_DATA_DIR": str(tmp_path / "data"), "GESTURE_API_KEYS": "fuzz-key"})
    srv.wait_ready()
    try:
        run = subprocess.run(
            [sys.executable, "-c", "from schemathesis.cli import schemathesis; schemathesis()", "run", str(REPO / "openapi" / "openapi.json"), "--url", srv.url,
             "-H", "Authorization: Bearer fuzz-key", "--mode", "all", "--checks", "all",
             "--exclude-checks", "positive_data_acceptance", "--max-examples", "10", "--max-time", "75",
             "--seed", "1", "--report-dir", str(tmp_path / "report")],
            capture_output=True, text=True, timeout=240, cwd=tmp_path)  # its cache stays out of the checkout
    finally:
        _, log = srv.stop()
    assert run.returncode == 0, run.stdout[-6000:]
    assert "Internal error" not in log and '"status": 500' not in log
