"""Every request in the README runs as written from a fresh clone: its shell blocks that talk to the service
run, in order, against a real server (the URL swapped for the test's port), with the repository's examples."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from app.settings import DEFAULT_MODEL_STORE
from tests.api.conftest import REPO, Server

LOCAL = "http://127.0.0.1:8000"


def shell_blocks(text: str, languages: tuple[str, ...] = ("", "bash", "sh")) -> list[str]:
    """The bodies of the fences in ``languages`` (``` and ```bash by default)."""
    blocks, current, language = [], None, ""
    for line in text.splitlines():
        if line.startswith("```"):
            if current is None:
                current, language = [], line[3:].strip()
            else:
                if language in languages:
                    blocks.append("\n".join(current) + "\n")
                current = None
        elif current is not None:
            current.append(line)
    return blocks


def python_clients() -> list[str]:
    """The README's Python that talks to a local service (the rest of its Python is code to read)."""
    return [b for b in shell_blocks((REPO / "README.md").read_text(encoding="utf-8"), ("python",))
            if "127.0.0.1:8000" in b]


def request_blocks() -> list[str]:
    blocks = shell_blocks((REPO / "README.md").read_text(encoding="utf-8"))
    return [b for b in blocks if (LOCAL in b or "app.client" in b) and "docker" not in b and "pip install" not in b]


def test_the_readme_has_requests_to_run() -> None:
    joined = "\n".join(request_blocks())
    assert "curl" in joined and "python -m app.client" in joined and "/v1/jobs" in joined and "--robot" in joined


@pytest.mark.slow
def test_every_request_in_the_readme_runs_as_written(tmp_path: Path) -> None:
    if not shutil.which("curl"):
        pytest.skip("curl is not installed")
    srv = Server([sys.executable, "-m", "app", "--port", "{port}", "--model-store", str(DEFAULT_MODEL_STORE)],
                 {"GESTURE_DATA_DIR": str(tmp_path / "data")}, cwd=REPO)
    clone = tmp_path / "clone"  # the files a fresh clone has, so the outputs land outside the repository
    shutil.copytree(REPO / "examples", clone / "examples")
    env = {**os.environ, "GESTURE_URL": srv.url, "PYTHONPATH": str(REPO),
           "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}"}
    try:
        srv.wait_ready(60)
        for block in request_blocks():
            script = "set -euo pipefail\n" + block.replace(LOCAL, srv.url)
            done = subprocess.run(["bash", "-c", script], cwd=clone, env=env, capture_output=True, text=True,
                                  timeout=300)
            assert done.returncode == 0, f"{block}\n--- stderr:\n{done.stderr[-2000:]}"
        assert python_clients(), "the README's Python clients were not found"
        for block in python_clients():
            script = block.replace("127.0.0.1:8000", srv.url.removeprefix("http://"))
            done = subprocess.run([sys.executable, "-c", script], cwd=clone, env=env, capture_output=True, text=True,
                                  timeout=120)
            assert done.returncode == 0 and ("'type': 'end'" in done.stdout or "155 frames" in done.stdout), \
                f"{block}\n--- stdout:\n{done.stdout[-500:]}\n--- stderr:\n{done.stderr[-2000:]}"
    finally:
        srv.stop()
    assert (clone / "gestures.bvh").read_text().startswith("HIERARCHY")
    assert (clone / "results.zip").stat().st_size > 0 and (clone / "motion").is_dir()
    assert (clone / "play.py").is_file() and (clone / "trajectory.json").is_file()
