"""Hostile input and misbehaving clients through a real server: 4xx with a reason, and the next request served."""

from __future__ import annotations

import asyncio
import io
import json
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import numpy as np
import pytest
import soundfile as sf
from starlette.websockets import WebSocketDisconnect

from app.api.disconnect import unless_disconnected
from app.errors import Cancelled
from app.pool import InferencePool
from app.settings import Settings
from tests.api.conftest import SERVER_ENV, AppFactory, Server, speech_wav
from tests.api.test_errors import assert_problem

HUGE = "9" * 400


def _still_serving(http: httpx.Client, wav: bytes) -> None:
    assert http.post("/v1/gestures", files={"audio": ("s.wav", wav)}, params={"seed": 1}).status_code == 200


@pytest.mark.parametrize("transcript", [
    f'[{{"word": "a", "start": {HUGE}, "end": 1}}]',  # service JSON
    '{"results": [{"alternatives": [{"words": [{"word": "a", "startTime": {"seconds": ' + HUGE + '}, '
    '"endTime": "1s"}]}]}]}',  # Google, protobuf Duration
    '{"words": [{"text": "a", "start": ' + HUGE + ', "end": 900, "confidence": 0.9}]}',  # AssemblyAI (ms)
    '[{"word": "a", "start": 0, "end": 1e400}]',
    f"0.1\t{HUGE}\tword\n",
])
def test_huge_numbers_in_transcripts_are_422(http: httpx.Client, wav_2s: bytes, transcript: str) -> None:
    response = http.post("/v1/gestures", files={"audio": ("s.wav", wav_2s), "transcript": ("t", transcript)})
    body = assert_problem(response, 422, "invalid-transcript")
    assert "time" in body["detail"]
    _still_serving(http, wav_2s)


def _float_wav(samples: np.ndarray, subtype: str = "FLOAT") -> bytes:
    buffer = io.BytesIO()
    sf.write(buffer, samples, 16000, subtype=subtype, format="WAV")
    return buffer.getvalue()


@pytest.mark.parametrize("fmt", ["bvh", "json", "jsonl", "sse"])
def test_float_wav_with_huge_samples_is_422_in_every_format(http: httpx.Client, wav_2s: bytes, fmt: str) -> None:
    samples = np.full(16000, 1e19, dtype=np.float32)
    response = http.post("/v1/gestures", files={"audio": ("s.wav", _float_wav(samples))}, params={"format": fmt})
    assert "±1" in assert_problem(response, 422, "invalid-audio")["detail"]
    _still_serving(http, wav_2s)


def test_audio_shorter_than_one_frame_is_422(http: httpx.Client) -> None:
    response = http.post("/v1/gestures", files={"audio": ("s.wav", _float_wav(np.zeros(1, np.float32)))})
    assert "50 ms" in assert_problem(response, 422, "invalid-audio")["detail"]


def test_problems_carry_the_instance(http: httpx.Client) -> None:
    body = assert_problem(http.get("/v1/models/nope"), 404, "model-not-found")
    assert body["instance"] == "/v1/models/nope"


def test_no_redirect_is_built_from_the_host_header(http: httpx.Client) -> None:
    response = http.get("/v1/models/", headers={"Host": "evil.example"}, follow_redirects=False)
    assert "location" not in response.headers
    assert "without the trailing slash" in assert_problem(response, 404, "not-found")["detail"]
    for nothing_there in ("/examples/", "/static/", "/v1/nothing/"):  # no hint to a path that is a 404 too
        assert "trailing slash" not in assert_problem(http.get(nothing_there), 404, "not-found")["detail"]


def _raw(port: int, data: bytes) -> socket.socket:
    sock = socket.create_connection(("127.0.0.1", port), timeout=10)
    sock.sendall(data)
    return sock


def _metric(http: httpx.Client, prefix: str) -> float:
    return sum(float(line.rsplit(" ", 1)[1]) for line in http.get("/metrics").text.splitlines()
               if line.startswith(prefix))


def test_upload_disconnect_is_499_not_500(server: Server, http: httpx.Client) -> None:
    before_500 = _metric(http, 'gesture_http_requests_total{method="POST",route="/v1/gestures",status="500"}')
    head = (b"POST /v1/gestures HTTP/1.1\r\nHost: x\r\nContent-Type: multipart/form-data; boundary=b\r\n"
            b"Content-Length: 100000\r\n\r\n--b\r\nContent-Disposition: form-data; name=\"audio\"; filename=\"a.wav\""
            b"\r\n\r\nRIFF")
    _raw(server.port, head).close()  # hang up half-way through the upload
    deadline = time.monotonic() + 10
    while _metric(http, 'gesture_http_requests_total{method="POST",route="/v1/gestures",status="499"}') < 1:
        assert time.monotonic() < deadline, "the disconnect was not counted as 499"
        time.sleep(0.05)
    assert _metric(http, 'gesture_http_requests_total{method="POST",route="/v1/gestures",status="500"}') == before_500
    records = [json.loads(line) for line in server.logs().splitlines() if line.startswith("{")]
    assert any(r.get("status") == 499 and r["level"] == "info" for r in records)  # logged as the client's doing
    assert not any("ClientDisconnect" in r.get("exception", "") or r["level"] == "error" and "disconnect" in
                   r.get("message", "").lower() for r in records)


def test_a_queued_request_whose_client_left_never_runs() -> None:
    """The pool's only worker is busy; the waiting request's client leaves: its job is dropped, not run."""

    async def scenario() -> tuple[bool, int]:
        pool = InferencePool(1, 2)
        release = threading.Event()
        ran = threading.Event()
        busy = asyncio.ensure_future(pool.run(release.wait))
        await asyncio.sleep(0.05)

        class LeavingClient:
            async def receive(self) -> dict:
                await asyncio.sleep(0.1)
                return {"type": "http.disconnect"}

        with pytest.raises(Cancelled):
            await unless_disconnected(LeavingClient(), lambda stop: pool.run(ran.set))  # type: ignore[arg-type]
        release.set()
        await busy
        await asyncio.sleep(0.05)
        return ran.is_set(), pool.admitted

    ran, admitted = asyncio.run(scenario())
    assert not ran and admitted == 0


def test_a_running_request_whose_client_left_stops() -> None:
    async def scenario() -> float:
        pool = InferencePool(1, 0)

        def generate(should_stop) -> None:  # type: ignore[no-untyped-def]
            deadline = time.monotonic() + 30
            while not should_stop() and time.monotonic() < deadline:
                time.sleep(0.001)

        class LeavingClient:
            async def receive(self) -> dict:
                await asyncio.sleep(0.1)
                return {"type": "http.disconnect"}

        start = time.monotonic()
        with pytest.raises(Cancelled):
            await unless_disconnected(LeavingClient(), lambda stop: pool.run(generate, stop))  # type: ignore[arg-type]
        while pool.admitted:  # the worker notices at its next step
            await asyncio.sleep(0.01)
        return time.monotonic() - start

    assert asyncio.run(scenario()) < 5


@pytest.fixture(scope="module")
def strict_server(model_store: Path, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    srv = Server([sys.executable, "-m", "app", "--port", "{port}", "--model-store", str(model_store),
                  "--default-model", "tiny"],
                 SERVER_ENV | {"GESTURE_BODY_TIMEOUT_SECONDS": "1", "GESTURE_KEEP_ALIVE_SECONDS": "1",
                               "GESTURE_HEADER_TIMEOUT_SECONDS": "1", "GESTURE_MIN_UPLOAD_BYTES_PER_SECOND": "1.5",
                               "GESTURE_MAX_LIVE_SESSIONS": "1",
                               "GESTURE_DATA_DIR": str(tmp_path_factory.mktemp("strict"))})
    srv.wait_ready()
    yield srv
    srv.stop()


def test_stalled_body_is_dropped_with_408(strict_server: Server) -> None:
    sock = _raw(strict_server.port, b"POST /v1/gestures HTTP/1.1\r\nHost: x\r\nContent-Type: multipart/form-data; "
                                    b"boundary=b\r\nContent-Length: 5000\r\n\r\n--b\r\n")
    start = time.monotonic()
    reply = sock.recv(4096).decode()
    assert reply.startswith("HTTP/1.1 408") and "application/problem+json" in reply
    assert time.monotonic() - start < 5
    sock.close()


@pytest.mark.parametrize("sent", [b"", b"GET /health/live HTTP/1.1\r\nHost: x\r\n"])
def test_connections_whose_headers_never_finish_are_closed(strict_server: Server, sent: bytes) -> None:
    """Slowloris: nothing at all, or a head without its blank line; closed after the header timeout."""
    socks = [_raw(strict_server.port, sent) for _ in range(20)]
    start = time.monotonic()
    for sock in socks:
        sock.settimeout(5)
        assert sock.recv(4096) == b""
        sock.close()
    assert time.monotonic() - start < 4
    assert httpx.get(strict_server.url + "/health/live").status_code == 200


def test_a_slow_body_after_a_complete_head_is_not_cut_by_the_header_deadline(strict_server: Server) -> None:
    """The head deadline (1 s here) ends with the head: a body trickling in for 2.5 s still gets its answer."""
    body = (b'--b\r\nContent-Disposition: form-data; name="audio"; filename="a.wav"\r\n\r\nnot a wav\r\n'
            b"--b--\r\n")
    sock = _raw(strict_server.port, b"POST /v1/gestures HTTP/1.1\r\nHost: x\r\nContent-Type: multipart/form-data; "
                                    b"boundary=b\r\nContent-Length: %d\r\n\r\n" % len(body))
    for byte in body[:5]:
        time.sleep(0.5)  # under the 1-s body stall limit each time, 2.5 s in all
        sock.sendall(bytes([byte]))
    sock.sendall(body[5:])
    sock.settimeout(5)
    assert sock.recv(4096).startswith(b"HTTP/1.1 422")  # the route's answer, not a closed connection
    sock.close()


@pytest.mark.parametrize(("head_start", "said"), [
    (b"", b"GESTURE_MIN_UPLOAD_BYTES_PER_SECOND"),  # a byte every 0.9 s from the start: 1.1 B/s
    (b"-" * 3000, b"bytes a second over the last"),  # 3000 bytes at once, then the trickle: far over on average
])
def test_a_trickling_body_is_dropped_once_it_falls_under_the_minimum_rate(strict_server: Server, head_start: bytes,
                                                                         said: bytes) -> None:
    """A byte now and then would reset the stall timer for ever: each second of waiting must bring 1.5 bytes,
    window by window, so a fast start buys no trickle either."""
    sock = _raw(strict_server.port, b"POST /v1/gestures HTTP/1.1\r\nHost: x\r\nContent-Type: multipart/form-data; "
                                    b"boundary=b\r\nContent-Length: 5000\r\n\r\n" + head_start)
    start = time.monotonic()
    sock.settimeout(0.9)
    reply = b""
    try:
        while time.monotonic() - start < 10:
            sock.sendall(b"-")  # under the 1-s stall limit each time
            try:
                reply += sock.recv(4096)
                break
            except TimeoutError:
                continue
        sock.settimeout(2)
        while chunk := sock.recv(4096):
            reply += chunk
    except OSError:
        pass
    sock.close()
    assert reply.startswith(b"HTTP/1.1 408"), reply
    assert said in reply and time.monotonic() - start < 6


@pytest.mark.parametrize("request_head", [
    b"GET /health/live HTTP/1.1\r\nHost: x\r\nX-Big: " + b"a" * 200_000,  # still arriving
    b"GET /health/live HTTP/1.1\r\nHost: x\r\nX-Big: " + b"a" * 100_000 + b"\r\n\r\n",  # whole, in one send
    b"GET /health/live HTTP/1.1\r\nHost: x\r\n" + b"".join(b"X-%d: %s\r\n" % (n, b"a" * 1000) for n in range(80))
    + b"\r\n",  # many headers, each small
])
def test_a_request_head_over_the_size_limit_is_431(strict_server: Server, request_head: bytes) -> None:
    sock = _raw(strict_server.port, request_head)
    sock.settimeout(5)
    reply = b""
    try:
        while chunk := sock.recv(4096):
            reply += chunk
    except ConnectionResetError:  # closed while the rest of our header was still on its way
        pass
    sock.close()
    head, _, body = reply.partition(b"\r\n\r\n")
    assert head.startswith(b"HTTP/1.1 431") and json.loads(body)["code"] == "headers-too-large"
    assert b"HTTP/1.1 200" not in reply
    assert httpx.get(strict_server.url + "/health/live", headers={"X-Fine": "a" * 8000}).status_code == 200


def test_a_live_client_that_reads_nothing_loses_its_session(strict_server: Server) -> None:
    """It sends a long utterance and never reads the frames: after the idle timeout (1 s) its one place is free."""
    import base64
    import os

    def frame(opcode: int, payload: bytes) -> bytes:  # a masked client frame
        mask, n = os.urandom(4), len(payload)
        size = bytes([0x80 | n]) if n < 126 else bytes([0x80 | 126]) + n.to_bytes(2, "big") if n < 65536 else \
            bytes([0x80 | 127]) + n.to_bytes(8, "big")
        masked = (np.frombuffer(payload, np.uint8) ^ np.resize(np.frombuffer(mask, np.uint8), n)).tobytes()
        return bytes([0x80 | opcode]) + size + mask + masked

    sock = socket.create_connection(("127.0.0.1", strict_server.port), timeout=10)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    key = base64.b64encode(os.urandom(16))
    sock.sendall(b"GET /v1/live?positions=true HTTP/1.1\r\nHost: x\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
                 b"Sec-WebSocket-Key: " + key + b"\r\nSec-WebSocket-Version: 13\r\n\r\n")
    assert sock.recv(12) == b"HTTP/1.1 101"
    sock.sendall(frame(1, json.dumps({"type": "start", "sample_rate": 16000, "channels": 1}).encode()))
    audio = np.zeros(16000 * 280, "<i2").tobytes()
    try:
        for i in range(0, len(audio), 64000):
            sock.sendall(frame(2, audio[i:i + 64000]))
        sock.sendall(frame(1, b'{"type": "end"}'))
    except OSError:
        pass  # the server may drop us while we are still sending
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline and "gesture_live_sessions 0.0" not in httpx.get(strict_server.url + "/metrics").text:
        time.sleep(0.2)
    assert "gesture_live_sessions 0.0" in httpx.get(strict_server.url + "/metrics").text
    sock.close()


def test_head_is_answered_like_get_without_a_body(http: httpx.Client) -> None:
    for path in ("/v1/models", "/v1/models/tiny", "/v1/jobs", "/docs", "/", "/health/live"):
        get, head = http.get(path), http.head(path)
        assert head.status_code == get.status_code == 200 and head.content == b"", path
        assert head.headers["content-type"] == get.headers["content-type"]
    metrics = http.get("/metrics").text  # counted under the route, as load balancers' probes should be
    assert 'method="HEAD",route="/health/live"' in metrics and 'method="HEAD",route="unmatched"' not in metrics


def test_head_reads_no_file(make_client, monkeypatch: pytest.MonkeyPatch) -> None:  # noqa: ANN001
    """A HEAD of the viewer, an example or a vendor script answers from the file's metadata: the file is not
    opened (the routes see a GET, which would read it all for the body to be dropped)."""
    import starlette.responses

    opened: list[str] = []
    real_open = starlette.responses.anyio.open_file

    async def spy(path, *args, **kwargs):  # noqa: ANN001, ANN002, ANN003, ANN202
        opened.append(str(path))
        return await real_open(path, *args, **kwargs)

    monkeypatch.setattr(starlette.responses.anyio, "open_file", spy)
    client = make_client()
    for path in ("/", "/examples/speech.wav", "/static/vendor/swagger-ui/swagger-ui-bundle.js"):
        head = client.head(path)
        assert head.status_code == 200 and head.content == b"" and int(head.headers["content-length"]) > 0, path
        assert opened == [], path
        get = client.get(path)
        assert len(get.content) == int(head.headers["content-length"]) and len(opened) == 1, path
        opened.clear()


def test_the_unread_rest_of_a_refused_body_is_not_taken_for_a_head(strict_server: Server) -> None:
    """An early refusal (here a 422 for the query) leaves 200 KB of body unread on a keep-alive connection."""
    body = b"x" * 200_000
    sock = _raw(strict_server.port, b"POST /v1/jobs?Format=json HTTP/1.1\r\nHost: x\r\nContent-Type: "
                                    b"multipart/form-data; boundary=b\r\nContent-Length: %d\r\n\r\n" % len(body) + body)
    sock.settimeout(3)
    reply = b""
    try:
        while chunk := sock.recv(65536):
            reply += chunk
    except (TimeoutError, ConnectionResetError):
        pass
    sock.close()
    assert reply.startswith(b"HTTP/1.1 422") and b"HTTP/1.1 431" not in reply


def test_pipelined_requests_are_all_answered(strict_server: Server) -> None:
    sock = _raw(strict_server.port, b"GET /health/live HTTP/1.1\r\nHost: x\r\n\r\n" * 3)
    sock.settimeout(5)
    reply = b""
    while reply.count(b'{"status":"live"}') < 3:
        chunk = sock.recv(4096)
        assert chunk, reply
        reply += chunk
    assert reply.count(b"HTTP/1.1 200") == 3
    sock.close()


def test_a_request_the_parser_refuses_is_problem_json(strict_server: Server) -> None:
    sock = _raw(strict_server.port, b"GET /health/live HTTP/1.1\r\nHost: x\r\nBad Header\r\n\r\n")
    sock.settimeout(5)
    reply = b""
    while chunk := sock.recv(4096):
        reply += chunk
    head, _, body = reply.partition(b"\r\n\r\n")
    assert head.startswith(b"HTTP/1.1 400") and b"application/problem+json" in head
    problem = json.loads(body)
    assert problem["code"] == "bad-http" and "well-formed headers" in problem["detail"]
    sock.close()


def test_idle_keep_alive_connections_are_closed(strict_server: Server) -> None:
    sock = _raw(strict_server.port, b"GET /health/live HTTP/1.1\r\nHost: x\r\n\r\n")
    reply = b""
    while b'{"status":"live"}' not in reply:  # head and body may come in separate packets
        reply += sock.recv(4096)
    assert reply.startswith(b"HTTP/1.1 200")
    sock.settimeout(5)
    start = time.monotonic()
    assert sock.recv(4096) == b""  # closed by the server
    assert time.monotonic() - start < 4
    sock.close()


def test_logs_are_one_json_object_per_line_with_the_trace(model_store: Path, tmp_path: Path) -> None:
    srv = Server([sys.executable, "-m", "app", "--port", "{port}", "--model-store", str(model_store),
                  "--default-model", "tiny"], SERVER_ENV | {"GESTURE_DATA_DIR": str(tmp_path)})
    trace = "4bf92f3577b34da6a3ce929d0e0e4736"
    try:
        srv.wait_ready()
        httpx.get(srv.url + "/v1/models", headers={"traceparent": f"00-{trace}-00f067aa0ba902b7-01"})
        httpx.post(srv.url + "/v1/gestures", files={"audio": ("s.wav", b"junk")})
    finally:
        _, err = srv.stop()
    lines = [json.loads(line) for line in err.splitlines() if line.strip()]  # every line is JSON
    assert lines and not any("color_message" in line for line in lines)
    assert any(line.get("trace_id") == trace and line.get("route") == "/v1/models" for line in lines)


def test_numpy_warnings_are_json_log_lines() -> None:
    """A numpy RuntimeWarning in the service's logging setup is one JSON line, not plain text on stderr."""
    code = ("from app.api.logs import configure_logging; configure_logging(); import numpy as np; "
            "np.log(np.zeros(1))")
    err = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stderr
    [line] = err.splitlines()
    record = json.loads(line)
    assert record["logger"] == "py.warnings" and record["level"] == "warning" and "divide by zero" in record["message"]


def test_transcript_has_its_own_size_limit(make_client: AppFactory) -> None:
    client = make_client(max_transcript_bytes=1000)
    wav = speech_wav(1.0)
    big = "[" + ",".join('{"word": "a", "start": 0.1, "end": 0.2}' for _ in range(60)) + "]"
    as_file = client.post("/v1/gestures", files={"audio": ("s.wav", wav), "transcript": ("t.json", big)})
    assert "GESTURE_MAX_TRANSCRIPT_BYTES" in assert_problem(as_file, 413, "over-limit")["detail"]
    as_field = client.post("/v1/gestures", files={"audio": ("s.wav", wav)}, data={"transcript": big})
    assert_problem(as_field, 413, "over-limit")
    assert client.post("/v1/gestures", files={"audio": ("s.wav", wav)}).status_code == 200


def test_more_words_than_speech_can_hold_is_refused_before_per_word_work(http: httpx.Client) -> None:
    """5,000 zero-length words on a 3-s clip: refused from the count alone (no text model, no alignment)."""
    words = "[" + ",".join(f'{{"word": "w{i}", "start": 1.0, "end": 1.0}}' for i in range(5000)) + "]"
    response = http.post("/v1/gestures", files={"audio": ("s.wav", speech_wav(3.0)), "transcript": ("t", words)})
    assert response.status_code in (413, 422)
    many = "[" + ",".join(f'{{"word": "w{i}", "start": {i * 0.02:.2f}, "end": {i * 0.02:.2f}}}'
                          for i in range(45)) + "]"  # under the test server's word limit, but 45 in one second
    dense = http.post("/v1/gestures", files={"audio": ("s.wav", speech_wav(1.0)), "transcript": ("t", many)})
    assert "a second" in assert_problem(dense, 422, "invalid-transcript")["detail"]


def test_5000_zero_length_words_at_the_default_word_limit_are_refused_by_the_count(make_client: AppFactory) -> None:
    """At the default limit (5,000 words) the same transcript passes the word limit and is refused by the rate."""
    client = make_client()
    words = "[" + ",".join(f'{{"word": "w{i}", "start": 1.0, "end": 1.0}}' for i in range(5000)) + "]"
    response = client.post("/v1/gestures", files={"audio": ("s.wav", speech_wav(3.0)), "transcript": ("t", words)})
    assert "5000 words for 3.00 s" in assert_problem(response, 422, "invalid-transcript")["detail"]


def test_admission_comes_before_the_body_is_read(make_client: AppFactory) -> None:
    client = make_client(workers=1, queue_size=0)
    pool = client.app.state.runtime.pool
    held = pool.admit()  # the only place is taken
    busy = client.post("/v1/gestures", files={"audio": ("s.wav", speech_wav(1.0))})
    assert_problem(busy, 503, "busy")
    transcript = "0\t0.5\thello\n"
    assert_problem(client.post("/v1/transcripts", content=transcript), 503, "busy")  # parsing is CPU work too
    held.release()
    assert client.post("/v1/gestures", files={"audio": ("s.wav", speech_wav(1.0))}).status_code == 200
    assert client.post("/v1/transcripts", content=transcript).json()["words"][0]["word"] == "hello"
    assert pool.admitted == 0


@pytest.mark.parametrize(("accept", "fmt", "status"), [
    ("application/xml", "bvh", 406), ("application/json", "bvh", 406), ("text/plain", "bvh", 200),
    ("text/*", "bvh", 200), ("*/*", "json", 200), ("application/json;q=0, text/html", "json", 406),
    ("application/x-ndjson", "jsonl", 200), ("text/event-stream", "json", 406),
    # the most specific range decides (RFC 9110 §12.5.1): a q=0 type is out even beside */*, and "0." is 0
    ("text/plain;q=0, */*", "bvh", 406), ("text/*;q=0, */*", "bvh", 406), ("text/plain;q=0.", "bvh", 406),
    ("*/*;q=0, text/plain;q=0.5", "bvh", 200), ("text/*;q=0, text/plain", "bvh", 200),
])
def test_accept_that_excludes_the_format_is_406(http: httpx.Client, wav_2s: bytes, accept: str, fmt: str,
                                                 status: int) -> None:
    response = http.post("/v1/gestures", files={"audio": ("s.wav", wav_2s)}, params={"format": fmt},
                         headers={"Accept": accept})
    assert response.status_code == status
    if status == 406:
        assert f"format={fmt}" in assert_problem(response, 406, "not-acceptable")["detail"]


def test_cors_refusal_is_a_problem(make_client: AppFactory) -> None:
    client = make_client(cors_origins=["https://app.example"])
    refused = client.options("/v1/gestures", headers={"Origin": "https://evil.example",
                                                      "Access-Control-Request-Method": "POST"})
    assert refused.status_code == 400 and refused.headers["content-type"] == "application/problem+json"
    assert "origin" in refused.json()["detail"] and refused.json()["code"] == "cors-refused"
    allowed = client.options("/v1/gestures", headers={"Origin": "https://app.example",
                                                      "Access-Control-Request-Method": "POST"})
    assert allowed.status_code == 200
    exposed = client.get("/health/live", headers={"Origin": "https://app.example"})
    assert "Content-Disposition" in exposed.headers["access-control-expose-headers"]


def _frames_made(url: str, model: str) -> float:
    with httpx.Client(base_url=url) as client:
        return _metric(client, f'gesture_frames_generated_total{{model="{model}"}}')


@pytest.mark.parametrize("fmt", ["bvh", "json"])
def test_queued_requests_of_clients_who_left_are_not_run(tmp_path: Path, fmt: str) -> None:
    """One worker busy with a 40-s request; three more 40-s requests queue behind it and hang up: the
    service makes the frames of the one live client, not 4 × 800."""
    srv = Server([sys.executable, "-m", "app", "--port", "{port}"],
                 SERVER_ENV | {"GESTURE_WORKERS": "1", "GESTURE_QUEUE_SIZE": "4", "GESTURE_DATA_DIR": str(tmp_path)})
    srv.wait_ready(timeout=60)
    try:
        wav = speech_wav(40.0)
        files = {"audio": ("s.wav", wav, "audio/wav")}
        request = httpx.Request("POST", srv.url + f"/v1/gestures?format={fmt}", files=files)
        raw = (f"POST /v1/gestures?format={fmt} HTTP/1.1\r\nHost: x\r\nContent-Type: {request.headers['content-type']}\r\n"
               f"Content-Length: {len(request.read())}\r\n\r\n").encode() + request.read()
        live: dict[str, httpx.Response] = {}
        first = threading.Thread(target=lambda: live.update(r=httpx.post(srv.url + "/v1/gestures", files=files,
                                                                         params={"format": fmt}, timeout=60)))
        first.start()
        time.sleep(0.1)
        gone = [_raw(srv.port, raw) for _ in range(3)]
        time.sleep(0.05)
        for sock in gone:
            sock.close()  # hang up while queued
        first.join(60)
        assert live["r"].status_code == 200
        time.sleep(1.0)
        made = _frames_made(srv.url, "demo")
        assert 800 <= made < 2 * 800, made
    finally:
        srv.stop()


def test_only_the_allowed_hosts_are_answered_but_probes_are(make_client: AppFactory) -> None:
    """DNS rebinding: a page that points its own name at the service sends that name as Host."""
    client = make_client(allowed_hosts=["gestures.example.com", "*.internal.example"])
    for host in ("gestures.example.com", "GESTURES.example.com:8443", "a.internal.example"):
        assert client.get("/v1/models", headers={"Host": host}).status_code == 200, host
    for host in ("attacker.example", "example.com", "internal.example", "gestures.example.com.evil",
                 "[gestures.example.com]evil.example", "[gestures.example.com]:x", "[gestures.example.com"):
        body = assert_problem(client.get("/v1/models", headers={"Host": host}), 400, "bad-request")
        assert "GESTURE_ALLOWED_HOSTS" in body["detail"] or "is not a host name" in body["detail"], host
    for probe in ("/health/live", "/health/ready", "/v2/health/ready", "/metrics"):  # a pod's IP as Host
        assert client.get(probe, headers={"Host": "10.1.2.3:8000"}).status_code == 200, probe
    with pytest.raises(WebSocketDisconnect):
        with client.websocket_connect("/v1/live", headers={"Host": "attacker.example"}) as ws:
            ws.receive_text()
    assert make_client().get("/v1/models", headers={"Host": "anything.example"}).status_code == 200  # unset: any
    for setting in ("[::1]", "localhost,[::1]", '["::1"]'):  # an IPv6 literal, bracketed or not, or a JSON list
        literal = make_client(allowed_hosts=Settings(allowed_hosts=setting).allowed_hosts)
        for host in ("[::1]", "[::1]:8000"):
            assert literal.get("/v1/models", headers={"Host": host}).status_code == 200, (setting, host)


@pytest.mark.parametrize(("path", "query", "headers", "status"), [
    ("/v1/gestures", "fps=7", b"", b"422"), ("/v1/gestures", "colour=red", b"", b"422"),
    ("/v1/gestures", "format=json", b"Accept: text/plain\r\n", b"406"), ("/v1/gestures", "model=nope", b"", b"404"),
    ("/v1/jobs", "model=nope", b"", b"404"), ("/v1/jobs", "fps=7", b"", b"422")])
def test_a_wrong_query_or_accept_is_answered_before_the_body_is_read(server: Server, path: str, query: str,
                                                                     headers: bytes, status: bytes) -> None:
    """The head says 1 MB is coming, and none is sent: the answer comes at once, and no 100 Continue first."""
    sock = _raw(server.port, b"POST " + path.encode() + b"?" + query.encode() + b" HTTP/1.1\r\nHost: x\r\nContent-Type: "
                             b"multipart/form-data; boundary=b\r\nContent-Length: 1000000\r\nExpect: 100-continue\r\n"
                + headers + b"\r\n")
    sock.settimeout(5)
    reply = sock.recv(4096)
    sock.close()
    assert reply.startswith(b"HTTP/1.1 " + status), reply


def _reply(port: int, head: bytes) -> bytes:
    sock = _raw(port, head)
    sock.settimeout(5)
    reply = b""
    try:
        while chunk := sock.recv(4096):
            reply += chunk
    except OSError:
        pass
    sock.close()
    return reply


@pytest.mark.parametrize(("head", "status", "said"), [
    (b"GET /v1/models HTTP/1.1\r\n\r\n", b"400", b"needs a Host header"),
    (b"GET /v1/models HTTP/1.1\r\nHost: a\r\nHost: b\r\n\r\n", b"400", b"2 Host headers"),
    (b"GET /v1/models HTTP/1.1\r\nHost: a, b\r\n\r\n", b"400", b"not a host name"),  # two, merged by a proxy
    (b"GET /v1/models HTTP/1.1\r\nHost: a@b\r\n\r\n", b"400", b"not a host name"),
    (b"GET /v1/models HTTP/1.1\r\nHost: a:xyz\r\n\r\n", b"400", b"not a host name"),
    (b"POST /v1/transcripts HTTP/1.1\r\nHost: a\r\nTransfer-Encoding: gzip, chunked\r\n\r\n"
     b"5\r\nhello\r\n0\r\n\r\n", b"501", b"reads chunked alone"),
    (b"POST /v1/transcripts HTTP/1.0\r\nTransfer-Encoding: chunked\r\n\r\n5\r\nhello\r\n0\r\n\r\n", b"400",
     b"HTTP/1.0 request cannot use Transfer-Encoding"),
    (b"GET /v1/models HTTP/2.0\r\nHost: a\r\n\r\n", b"505", b"this service speaks HTTP/1.1"),
    (b"POST /v1/transcripts HTTP/1.1\r\nHost: a\r\nConnection: Upgrade, HTTP2-Settings\r\nUpgrade: h2c\r\n"
     b"HTTP2-Settings: AAMAAABkAAQCAAAAAAIAAAAA\r\nContent-Length: 12\r\n\r\n0\t0.5\thello\n", b"400",
     b"curl --http1.1"),  # as curl --http2 sends it: uvicorn would hand the app no body
])
def test_a_head_rfc_9112_refuses_is_refused(server: Server, head: bytes, status: bytes, said: bytes) -> None:
    """No Host or two (a proxy routing on the other would send it elsewhere), a coding left on the body, chunks in
    HTTP/1.0, a version this service does not speak."""
    reply = _reply(server.port, head)
    assert reply.startswith(b"HTTP/1.1 " + status) and said in reply, reply
    assert b"application/problem+json" in reply
    assert _reply(server.port, b"GET /health/live HTTP/1.0\r\n\r\n").startswith(b"HTTP/1.1 200")  # 1.0 needs none
    assert _reply(server.port, b"GET /health/live HTTP/1.1\r\nHost: a\r\nConnection: Upgrade, HTTP2-Settings\r\n"
                               b"Upgrade: h2c\r\n\r\n").startswith(b"HTTP/1.1 200")  # no body to lose
    chunked = (b"POST /v1/transcripts HTTP/1.1\r\nHost: a\r\nTransfer-Encoding: chunked\r\nConnection: close\r\n"
               b"\r\nc\r\n0\t0.5\thello\n\r\n0\r\n\r\n")
    assert _reply(server.port, chunked).startswith(b"HTTP/1.1 200")
