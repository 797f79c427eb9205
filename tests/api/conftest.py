"""HTTP fixtures: a model store of tiny bundles, WAV bytes, a real uvicorn server on loopback, in-process apps."""

from __future__ import annotations

import io
import json
import os
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import httpx
import numpy as np
import pytest
import soundfile as sf
from fastapi.testclient import TestClient

from app.main import create_app
from app.settings import Settings
from tests.fixtures.tiny_bundle import build_tiny_bundle

REPO = Path(__file__).resolve().parents[2]
SERVER_ENV = {  # limits small enough to test, large enough for the 30 s latency check
    "GESTURE_MAX_AUDIO_SECONDS": "40",
    "GESTURE_MAX_WORDS": "50",
    "GESTURE_MAX_UPLOAD_BYTES": str(3 * 1024 * 1024),
    "GESTURE_WORKERS": "2",
    "GESTURE_QUEUE_SIZE": "4",
}


def speech_wav(seconds: float, rate: int = 16000, seed: int = 0) -> bytes:
    """A speech-like WAV: a 120–220 Hz gliding tone with syllable-rate amplitude modulation and a little noise."""
    t = np.arange(int(round(seconds * rate))) / rate
    rng = np.random.default_rng(seed)
    pitch = 170 + 50 * np.sin(2 * np.pi * 0.5 * t)
    voice = np.sin(2 * np.pi * np.cumsum(pitch) / rate) * (0.5 + 0.5 * np.sin(2 * np.pi * 4 * t)) ** 2
    samples = 0.4 * voice + 0.01 * rng.standard_normal(t.shape)
    buffer = io.BytesIO()
    sf.write(buffer, samples.astype(np.float32), rate, subtype="PCM_16", format="WAV")
    return buffer.getvalue()


def words_json(n: int, seconds: float) -> str:
    """n words spread evenly over ``seconds`` in the service's JSON transcript format."""
    step = seconds / max(n, 1)
    names = ["so", "I", "think", "we", "should", "go", "there", "now"]
    return json.dumps([{"word": names[i % len(names)], "start": round(i * step, 3),
                        "end": round(i * step + step * 0.8, 3)} for i in range(n)])


def words_tsv(n: int, seconds: float) -> str:
    step = seconds / max(n, 1)
    return "".join(f"{i * step:.3f}\t{i * step + step * 0.8:.3f}\tword{i}\n" for i in range(n))


@pytest.fixture(scope="session")
def model_store(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A store with two valid tiny bundles ('tiny', 'tiny-b') and one that fails its hash check ('broken')."""
    store = tmp_path_factory.mktemp("model_store")
    build_tiny_bundle(store, "tiny")
    build_tiny_bundle(store, "tiny-b", version="2.0.0", seed=1)
    broken = build_tiny_bundle(store, "broken")
    with (broken / "skeleton.bvh").open("a") as handle:
        handle.write("\n")  # one byte changed: the sha256 no longer matches the manifest
    return store


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


class Server:
    """A `python -m app` subprocess on a free loopback port."""

    def __init__(self, args: list[str], env: dict[str, str], cwd: Path = REPO, port: int | None = None) -> None:
        self.port = port or free_port()
        self.data_dir = Path(env["GESTURE_DATA_DIR"]) if "GESTURE_DATA_DIR" in env else None
        self.url = f"http://127.0.0.1:{self.port}"
        full_env = {**os.environ, **env, "PYTHONPATH": str(REPO)}
        command = [a.replace("{port}", str(self.port)) for a in args]
        # The log goes to a file, not a pipe: a pipe nobody reads fills up and blocks the server's logging.
        self.log = tempfile.TemporaryFile(mode="w+", encoding="utf-8")
        self.process = subprocess.Popen(command, env=full_env, cwd=cwd, stdout=subprocess.DEVNULL,
                                        stderr=self.log, text=True)

    def wait_ready(self, timeout: float = 30.0, path: str = "/health/ready") -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.process.poll() is not None:
                raise RuntimeError(f"server exited with {self.process.returncode}: {self.logs()}")
            try:
                if httpx.get(self.url + path, timeout=1.0).status_code == 200:
                    return
            except httpx.HTTPError:
                pass
            time.sleep(0.05)
        raise RuntimeError(f"server at {self.url} not ready after {timeout} s")

    def stop(self) -> tuple[int, str]:
        """SIGTERM (graceful) and collect the logs."""
        self.process.terminate()
        try:
            self.process.wait(timeout=20)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait()
        return self.process.returncode, self.logs()

    def logs(self) -> str:
        """Everything the server wrote to stderr so far."""
        self.log.seek(0)
        return self.log.read()


@pytest.fixture(scope="session")
def server(model_store: Path, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    """The real service (uvicorn, `python -m app`) on loopback, serving the tiny store."""
    data = tmp_path_factory.mktemp("server-data")
    srv = Server([sys.executable, "-m", "app", "--port", "{port}", "--model-store", str(model_store),
                  "--default-model", "tiny"], SERVER_ENV | {"GESTURE_DATA_DIR": str(data)})
    try:
        srv.wait_ready()
        yield srv
    finally:
        srv.stop()


@pytest.fixture(scope="session")
def http(server: Server) -> Iterator[httpx.Client]:
    with httpx.Client(base_url=server.url, timeout=60.0) as client:
        yield client


@pytest.fixture(scope="session")
def wav_2s() -> bytes:
    return speech_wav(2.0)


AppFactory = Callable[..., TestClient]


@pytest.fixture
def make_client(model_store: Path, tmp_path: Path) -> Iterator[AppFactory]:
    """In-process apps (lifespan run, bundles loaded) for settings the shared server does not have."""
    clients: list[TestClient] = []

    def make(**overrides: object) -> TestClient:
        defaults = {"model_store": model_store, "default_model": "tiny", "data_dir": tmp_path / f"data{len(clients)}"}
        settings = Settings(**(defaults | overrides))
        client = TestClient(create_app(settings), raise_server_exceptions=False)
        client.__enter__()
        clients.append(client)
        deadline = time.monotonic() + 10
        while not client.app.state.runtime.store.loaded and time.monotonic() < deadline:
            time.sleep(0.01)
        return client

    yield make
    for client in clients:
        client.__exit__(None, None, None)
