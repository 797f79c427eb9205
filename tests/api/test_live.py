"""WS /v1/live through a real server: real-time latency with three sessions, equality with /v1/gestures,
and every malformed or over-limit session ended with an error message and the right close code."""

from __future__ import annotations

import json
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import numpy as np
import pytest
import soundfile as sf
from starlette.testclient import TestClient
from starlette.websockets import WebSocketDisconnect

from app.live_client import stream_live
from app.settings import DEFAULT_MODEL_STORE
from benchmarks.timing import speechlike
from tests.api.conftest import REPO, Server

SENTENCE = "so I think that we should all go there now because it is getting late".split()


@pytest.fixture(scope="module")
def demo_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    """The default bundle (the real windowed encoder) behind `python -m app`."""
    data = tmp_path_factory.mktemp("live-data")
    srv = Server([sys.executable, "-m", "app", "--port", "{port}", "--model-store", str(DEFAULT_MODEL_STORE)],
                 {"GESTURE_DATA_DIR": str(data)}, cwd=REPO)
    try:
        srv.wait_ready(60)
        yield srv
    finally:
        srv.stop()


@pytest.fixture(scope="module")
def speech(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """6 s of 44.1 kHz stereo speech-like audio and its words (JSON), as files a client would hold."""
    folder = tmp_path_factory.mktemp("live-speech")
    sf.write(folder / "s.wav", speechlike(6.0, 44100, 2), 44100, subtype="PCM_16")
    words = [{"word": w, "start": round(0.2 + 0.4 * i, 3), "end": round(0.5 + 0.4 * i, 3)} for i, w in enumerate(SENTENCE)]
    (folder / "w.json").write_text(json.dumps(words))
    return folder / "s.wav", folder / "w.json"


def test_live_frames_arrive_within_the_latency_bound_with_three_sessions(demo_server: Server,
                                                                        speech: tuple[Path, Path]) -> None:
    """Audio paced in real time in 100-ms chunks, words 0.3 s after they end, three sessions at once."""
    results: list = [None] * 3

    def session(i: int) -> None:
        results[i] = stream_live(demo_server.url, *speech, seed=i)

    threads = [threading.Thread(target=session, args=(i,)) for i in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(60)
    for result in results:
        assert result.last == {"type": "end", "frame_count": 120, "words": len(SENTENCE)} and result.close_code == 1000
        assert [f["index"] for f in result.frames] == list(range(120))
        latencies = sorted(result.latencies)
        print(result.summary())
        assert np.median(latencies) <= 1.2 and latencies[int(0.95 * len(latencies))] <= 1.4


def test_live_equals_gestures_for_the_same_seed(demo_server: Server, speech: tuple[Path, Path]) -> None:
    """Every word before its frames are due: the live frames are the /v1/gestures frames."""
    wav, words = speech
    live = stream_live(demo_server.url, wav, words, realtime=False, words_first=True, chunk_seconds=0.07,
                       seed=11, rotation="expmap", fps=30)
    body = httpx.post(demo_server.url + "/v1/gestures", params={"format": "json", "seed": 11, "rotation": "expmap",
                                                                "fps": 30},
                      files={"audio": ("s.wav", wav.read_bytes()), "transcript": ("w.json", words.read_bytes())},
                      timeout=60).json()
    assert live.header["seed"] == 11 and live.header["joints"] == body["joints"]
    assert set(body) - set(live.header) == {"duration", "frame_count", "frames"}  # the stream header's fields
    assert len(live.frames) == len(body["frames"]) == live.last["frame_count"]
    np.testing.assert_allclose([f["rotations"] for f in live.frames], body["frames"], atol=1e-5, rtol=0)


# --- refusals: in-process app on the tiny bundle ----------------------------------------------------------------


START = {"type": "start", "sample_rate": 16000, "channels": 1, "encoding": "pcm_s16le"}


def ended(ws, expect_code: int) -> dict:  # noqa: ANN001
    """The error message a session ends with (frames made before it skipped), and its close code."""
    message = json.loads(ws.receive_text())
    while message["type"] == "frame":
        message = json.loads(ws.receive_text())
    with pytest.raises(WebSocketDisconnect) as closed:
        ws.receive_text()
    assert closed.value.code == expect_code, message
    return message


@pytest.mark.parametrize(("first", "code", "status"), [
    ("not json", 1003, 400),
    (json.dumps(["start"]), 1003, 400),
    (json.dumps({"type": "audio"}), 1003, 400),
    (json.dumps(START | {"encoding": "mp3"}), 1003, 422),
    (json.dumps(START | {"sample_rate": "16000"}), 1003, 422),
    (json.dumps(START | {"channels": 0}), 1003, 422),
    (json.dumps(START | {"encoding": ["pcm_s16le"]}), 1003, 422),  # not a TypeError and a 1011
    (json.dumps(START | {"encoding": {"a": 1}}), 1003, 422),
    (json.dumps({k: v for k, v in START.items() if k != "sample_rate"}), 1003, 422),
    (json.dumps(START).encode(), 1003, 400),  # the start as a binary message
])
def test_bad_start_messages_end_the_session_clearly(make_client, first: str, code: int, status: int) -> None:  # noqa: ANN001
    client: TestClient = make_client()
    with client.websocket_connect("/v1/live") as ws:
        ws.send_bytes(first) if isinstance(first, bytes) else ws.send_text(first)
        message = ended(ws, code)
    assert message["type"] == "error" and message["status"] == status and message["detail"]
    if isinstance(first, bytes):
        assert "text message (JSON), not binary" in message["detail"]
    elif first.startswith('{"type": "start"') and "sample_rate" not in first:
        assert 'has no "sample_rate"' in message["detail"]
    assert client.get("/health/live").status_code == 200  # and the service keeps serving


def test_bad_messages_mid_session_and_limits(make_client) -> None:  # noqa: ANN001
    client: TestClient = make_client(max_audio_seconds=1.0, max_words=2, max_upload_bytes=30000)
    for bad, code, status in (
        (lambda ws: ws.send_text("{"), 1003, 400),
        (lambda ws: ws.send_text(json.dumps({"type": "words", "words": [{"word": "a", "start": 2, "end": 1}]})),
         1003, 422),
        (lambda ws: ws.send_text(json.dumps({"type": "words", "words": [{"word": "a", "start": 0, "end": 1}] * 3})),
         1008, 413),
        (lambda ws: ws.send_bytes(np.zeros(17000, "<i2").tobytes()), 1008, 413),  # over 1 s of audio
        (lambda ws: [ws.send_bytes(np.zeros(4000, "<f4").tobytes()) for _ in range(2)], 1008, 413),  # over the bytes
        (lambda ws: ws.send_text(json.dumps({"type": "pause"})), 1003, 400),
        (lambda ws: ws.send_bytes(b'{"type": "end"}'), 1003, 400),  # not 15 bytes of audio, then an idle timeout
        (lambda ws: ws.send_text('{"type": "words", "words": [{"word": "a", "start": 0, "end": 1%s}]}' % ("0" * 400)),
         1003, 422),  # a time of 400 digits: not an OverflowError
        (lambda ws: ws.send_text('{"type": "words", "words": ' + "[" * 50_000 + "]" * 50_000 + "}"), 1003, 400),
        # a word far past the longest session: refused before any text row is made for it
        (lambda ws: ws.send_text(json.dumps({"type": "words", "words": [{"word": "later", "start": 9e6, "end": 9e6 + 1}]})),
         1008, 413),
    ):
        with client.websocket_connect("/v1/live?seed=1") as ws:
            ws.send_text(json.dumps(START))
            assert json.loads(ws.receive_text())["type"] == "header"
            bad(ws)
            message = ended(ws, code)
            assert message["status"] == status, message
    with client.websocket_connect("/v1/live?seed=1") as ws:  # a second start says what to do instead
        ws.send_text(json.dumps(START))
        assert json.loads(ws.receive_text())["type"] == "header"
        ws.send_text(json.dumps(START))
        message = ended(ws, 1003)
        assert message["status"] == 400 and "already started" in message["detail"]
    with client.websocket_connect("/v1/live?seed=1") as ws:  # words that overlap those of an earlier message
        ws.send_text(json.dumps(START))
        assert json.loads(ws.receive_text())["type"] == "header"
        ws.send_text(json.dumps({"type": "words", "words": [{"word": "so", "start": 0.1, "end": 0.5}]}))
        ws.send_text(json.dumps({"type": "words", "words": [{"word": " I", "start": 0.3, "end": 0.6}]}))
        message = ended(ws, 1003)
        assert message["status"] == 422 and '"I" (words message 2, word 0, 0.300-0.600 s) overlaps "so"' in message["detail"]


def test_bad_query_and_unknown_model(make_client) -> None:  # noqa: ANN001
    client: TestClient = make_client()
    for query, code, status in (("fps=25", 1003, 400), ("seed=-1", 1003, 400), ("rotation=axis", 1003, 400),
                                ("seed=1&seed=2", 1003, 400), ("model=nope", 1008, 404)):
        with client.websocket_connect(f"/v1/live?{query}") as ws:
            ws.send_text(json.dumps(START))
            assert ended(ws, code)["status"] == status


def test_api_key_by_header_or_start_message(make_client) -> None:  # noqa: ANN001
    client: TestClient = make_client(api_keys=["secret"])
    with client.websocket_connect("/v1/live") as ws:
        ws.send_text(json.dumps(START))
        assert ended(ws, 1008)["status"] == 401
    with client.websocket_connect("/v1/live") as ws:
        ws.send_text(json.dumps(START | {"api_key": "wrong"}))
        assert ended(ws, 1008)["status"] == 401
    for headers, start in (({"Authorization": "Bearer secret"}, START), ({}, START | {"api_key": "secret"})):
        with client.websocket_connect("/v1/live", headers=headers) as ws:
            ws.send_text(json.dumps(start))
            assert json.loads(ws.receive_text())["type"] == "header"
            ws.send_bytes(np.zeros(16000, "<i2").tobytes())
            ws.send_text(json.dumps({"type": "end"}))
            messages = [json.loads(ws.receive_text()) for _ in range(21)]
            assert messages[-1] == {"type": "end", "frame_count": 20, "words": 0}


def test_pages_of_other_sites_may_not_open_sessions(make_client) -> None:  # noqa: ANN001
    def opens(client: TestClient, headers: dict[str, str]) -> bool:
        with client.websocket_connect("/v1/live", headers=headers) as ws:
            ws.send_text(json.dumps(START))
            message = json.loads(ws.receive_text())
            if message["type"] == "header":
                return True
            assert message["status"] == 403 and "GESTURE_CORS_ORIGINS" in message["detail"], message
            with pytest.raises(WebSocketDisconnect) as closed:
                ws.receive_text()
            assert closed.value.code == 1008
            return False

    closed_to_others: TestClient = make_client()
    assert not opens(closed_to_others, {"Origin": "https://evil.example"})
    assert not opens(closed_to_others, {"Origin": "null"})  # a sandboxed frame or a file:// page
    assert "\ngesture_live_sessions 0.0\n" in closed_to_others.get("/metrics").text  # refused ones took no place
    assert opens(closed_to_others, {"Origin": "http://testserver"})  # the service's own viewer (Host: testserver)
    assert opens(closed_to_others, {})  # not a browser
    listed: TestClient = make_client(cors_origins=["https://app.example"])
    assert opens(listed, {"Origin": "https://app.example"})
    assert not opens(listed, {"Origin": "https://evil.example"})
    assert opens(make_client(cors_origins=["*"]), {"Origin": "https://any.example"})


def test_half_an_emoji_in_a_word_is_read_as_the_replacement_character(make_client) -> None:  # noqa: ANN001
    client: TestClient = make_client()
    with client.websocket_connect("/v1/live?seed=1") as ws:
        ws.send_text(json.dumps(START))
        assert json.loads(ws.receive_text())["type"] == "header"
        ws.send_text('{"type": "words", "words": [{"word": "a\\udc00b", "start": 0.1, "end": 0.4}]}')
        ws.send_bytes(np.zeros(16000, "<i2").tobytes())
        ws.send_text(json.dumps({"type": "end"}))
        messages = [json.loads(ws.receive_text()) for _ in range(21)]
    assert messages[-1] == {"type": "end", "frame_count": 20, "words": 1}


def test_only_so_many_connections_may_be_starting(make_client, monkeypatch: pytest.MonkeyPatch) -> None:  # noqa: ANN001
    """Each connection that has not sent its start message may hold a 16-MiB message the server buffers."""
    import app.api.live

    monkeypatch.setattr(app.api.live, "GIVE_WAY_SECONDS", 60.0)  # none is displaced however slow this machine is
    client: TestClient = make_client(max_live_sessions=1)  # two may be starting
    runtime = client.app.state.runtime
    other = TestClient(client.app, client=("10.0.0.2", 40000))  # a second client address: neither holds over half
    with client.websocket_connect("/v1/live") as first, other.websocket_connect("/v1/live") as second:
        deadline = time.monotonic() + 10
        while len(runtime.live_starting) < 2 and time.monotonic() < deadline:  # both wait for their start message
            time.sleep(0.01)
        with TestClient(client.app, client=("10.0.0.3", 40000)).websocket_connect("/v1/live") as third:
            message = ended(third, 1008)
            assert message["status"] == 503 and "starting" in message["detail"]
        first.send_text(json.dumps(START))  # one at a time: sent together, either may take the place
        assert json.loads(first.receive_text())["type"] == "header"
        second.send_text(json.dumps(START))
        assert ended(second, 1008)["status"] == 503  # the one place is taken
    with client.websocket_connect("/v1/live") as again:  # the starting places were given back
        again.send_text(json.dumps(START))
        assert json.loads(again.receive_text())["type"] == "header"
    keyed: TestClient = make_client(max_live_sessions=1, api_keys=["k1"])
    with keyed.websocket_connect("/v1/live"), keyed.websocket_connect("/v1/live"):
        deadline = time.monotonic() + 10
        while len(keyed.app.state.runtime.live_starting) < 2 and time.monotonic() < deadline:
            time.sleep(0.01)
        with keyed.websocket_connect("/v1/live", headers={"Authorization": "Bearer k1"}) as holder:  # not capped
            holder.send_text(json.dumps(START))
            assert json.loads(holder.receive_text())["type"] == "header"


def test_connections_that_send_nothing_give_way_to_new_ones(make_client) -> None:  # noqa: ANN001
    """Silent connections that fill the starting places (an attack, or clients that never start) are displaced,
    oldest first, by new connections once they have waited a second: they cannot keep real clients out."""
    client: TestClient = make_client(max_live_sessions=1)  # two may be starting
    runtime = client.app.state.runtime
    with client.websocket_connect("/v1/live") as first, client.websocket_connect("/v1/live") as second:
        deadline = time.monotonic() + 10
        while len(runtime.live_starting) < 2 and time.monotonic() < deadline:
            time.sleep(0.01)
        time.sleep(1.1)  # both have sent nothing for over GIVE_WAY_SECONDS
        with client.websocket_connect("/v1/live") as newcomer:
            message = ended(first, 1008)  # the oldest gave way
            assert message["status"] == 503 and "gave its place to a newer one" in message["detail"]
            newcomer.send_text(json.dumps(START))
            assert json.loads(newcomer.receive_text())["type"] == "header"
        second.send_text(json.dumps(START))  # not displaced: it may still start (the one place is free again)
        assert json.loads(second.receive_text())["type"] == "header"


def test_one_address_cannot_hold_the_starting_places(make_client, monkeypatch: pytest.MonkeyPatch) -> None:  # noqa: ANN001
    """However fast one client address opens connections, a connection from another finds a place: the oldest
    connection of an address holding over half the places gives way at once, young or not."""
    import app.api.live

    monkeypatch.setattr(app.api.live, "GIVE_WAY_SECONDS", 60.0)  # the age rule out of the way
    client: TestClient = make_client(max_live_sessions=2)  # four may be starting
    runtime = client.app.state.runtime
    flood = [client.websocket_connect("/v1/live") for _ in range(4)]
    sockets = [ws.__enter__() for ws in flood]
    try:
        deadline = time.monotonic() + 10
        while len(runtime.live_starting) < 4 and time.monotonic() < deadline:
            time.sleep(0.01)
        with TestClient(client.app, client=("10.0.0.9", 40000)).websocket_connect("/v1/live") as real:
            assert "gave its place to a newer one" in ended(sockets[0], 1008)["detail"]  # the flood's oldest
            real.send_text(json.dumps(START))
            assert json.loads(real.receive_text())["type"] == "header"
    finally:
        for ws in flood:
            ws.__exit__(None, None, None)


def test_sessions_beyond_the_limit_are_refused_and_counted(make_client) -> None:  # noqa: ANN001
    client: TestClient = make_client(max_live_sessions=1)
    with client.websocket_connect("/v1/live") as first:
        first.send_text(json.dumps(START))
        assert json.loads(first.receive_text())["type"] == "header"
        assert "gesture_live_sessions 1.0" in client.get("/metrics").text
        with client.websocket_connect("/v1/live") as second:
            second.send_text(json.dumps(START))  # the place is taken once the session starts (and is authorised)
            message = ended(second, 1008)
            assert message["status"] == 503 and "GESTURE_MAX_LIVE_SESSIONS" in message["detail"]
    assert "gesture_live_sessions 0.0" in client.get("/metrics").text


def test_quiet_and_vanished_clients_free_their_session(make_client) -> None:  # noqa: ANN001
    import time

    client: TestClient = make_client(body_timeout_seconds=0.3, max_live_sessions=1)
    with client.websocket_connect("/v1/live") as ws:
        ws.send_text(json.dumps(START))
        assert json.loads(ws.receive_text())["type"] == "header"
        message = ended(ws, 1008)  # nothing for 0.3 s
        assert message["status"] == 408 and "GESTURE_BODY_TIMEOUT_SECONDS" in message["detail"]
    with client.websocket_connect("/v1/live") as ws:
        ws.send_text(json.dumps(START))
        ws.receive_text()
        ws.send_bytes(np.zeros(8000, "<i2").tobytes())
        ws.close()  # gone mid-session
    deadline = time.monotonic() + 5
    while "gesture_live_sessions 0.0" not in client.get("/metrics").text and time.monotonic() < deadline:
        time.sleep(0.05)
    assert "gesture_live_sessions 0.0" in client.get("/metrics").text  # the one place is free again
    with client.websocket_connect("/v1/live") as ws:
        ws.send_text(json.dumps(START))
        assert json.loads(ws.receive_text())["type"] == "header"
    # A client that keeps its place with a message now and then, under the idle timeout, but sends no audio
    # (or far less than real time): ended once its audio is the idle timeout behind.
    with client.websocket_connect("/v1/live") as ws:
        ws.send_text(json.dumps(START))
        ws.receive_text()
        for _ in range(6):  # 0.9 s: a message each 0.15 s, 2 bytes of audio (62 µs) each
            time.sleep(0.15)
            ws.send_text(json.dumps({"type": "words", "words": []}))
            ws.send_bytes(b"\0\0")
        message = ended(ws, 1008)
        assert message["status"] == 408 and "behind real time, more than 0.3 s" in message["detail"], message


def test_the_readmes_tts_snippet_gets_every_frame_and_the_end(demo_server: Server,
                                                             monkeypatch: pytest.MonkeyPatch) -> None:
    """The README's streaming-TTS example, run as written (the example utterance is its TTS): every frame, in
    order, and the end; nothing after the end message is lost."""
    readme = (REPO / "README.md").read_text(encoding="utf-8")
    snippet = readme.split("Driving it from a streaming TTS", 1)[1].split("```python\n", 1)[1].split("```", 1)[0]
    monkeypatch.chdir(REPO)  # it reads examples/ as from the checkout
    scope: dict = {}
    exec(snippet.replace("ws://127.0.0.1:8000", demo_server.url.replace("http://", "ws://")), scope)  # noqa: S102
    received = scope["messages"]
    assert received[0]["type"] == "header" and received[-1] == {"type": "end", "frame_count": 155, "words": 13}
    assert [m["index"] for m in received[1:-1]] == list(range(155))


def test_a_fast_client_stays_within_a_few_seconds_of_the_frames(demo_server: Server, speech: tuple[Path, Path],
                                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    """Without pacing, stream_live sends audio only AHEAD_SECONDS beyond the last frame back: a client far
    ahead fills the connection until the server's keepalive pings go unanswered and it closes (1011)."""
    import app.live_client as live_client

    monkeypatch.setattr(live_client, "AHEAD_SECONDS", 1.5)
    gaps: list[float] = []
    real_connect = live_client.connect

    def connect(*args, **kwargs):  # noqa: ANN002, ANN003, ANN202
        ws = real_connect(*args, **kwargs)
        send, sent = ws.send, [0]

        def counted(data):  # noqa: ANN001, ANN202
            if isinstance(data, bytes):
                sent[0] += len(data) // 4  # 16-bit stereo sample frames
                gaps.append(sent[0] / 44100 - live_client._last_time(result_holder[0]))
            return send(data)
        ws.send = counted
        return ws

    result_holder: list[live_client.LiveResult] = []
    real_result = live_client.LiveResult
    monkeypatch.setattr(live_client, "LiveResult", lambda: result_holder.append(real_result()) or result_holder[0])
    monkeypatch.setattr(live_client, "connect", connect)
    wav, words = speech
    result = live_client.stream_live(demo_server.url, wav, words, realtime=False, seed=1)
    assert len(result.frames) == 120 and result.last["type"] == "end"
    assert max(gaps) <= 1.5 + 0.1 + 1e-9  # never more than AHEAD_SECONDS and one 100-ms chunk ahead


def test_a_refused_query_is_said_to_a_client_that_sends_its_start_at_once(demo_server: Server) -> None:
    """The README's client sends the start message right after connecting; the server refuses the query at
    once. Closing with that message unread reset the connection, and the client saw a bare close instead of
    the error (0-5 times in 20 here): the server now reads it first, and names the code in the close."""
    from websockets.exceptions import ConnectionClosed
    from websockets.sync.client import connect

    for _ in range(10):
        with connect(demo_server.url.replace("http://", "ws://") + "/v1/live?format=json") as ws:
            ws.send(json.dumps(START))
            message = json.loads(ws.recv(timeout=10))
            with pytest.raises(ConnectionClosed) as closed:
                ws.recv(timeout=10)
        assert message["type"] == "error" and message["code"] == "bad-message", message
        assert closed.value.rcvd is not None and (closed.value.rcvd.code, closed.value.rcvd.reason) == (1003, "bad-message")


def test_live_command_line_client_writes_the_frames(demo_server: Server, speech: tuple[Path, Path], tmp_path: Path,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    from app.client import main

    out = tmp_path / "frames.jsonl"
    wav, words = speech
    code = main(["live", str(wav), "--transcript", str(words), "--url", demo_server.url, "--fast", "--words-first",
                 "--seed", "2", "-o", str(out)])
    assert code == 0 and "120 frames" in capsys.readouterr().err
    session = [json.loads(line) for line in out.read_text().splitlines()]  # header, frames, end
    assert session[0]["type"] == "header" and session[-1]["type"] == "end" and session[-1]["frame_count"] == 120
    assert [m["index"] for m in session[1:-1]] == list(range(120))
    assert main(["live", str(wav), "--url", demo_server.url, "--fast", "--model", "nope"]) == 1  # error said
    assert main(["live", str(wav), "--url", demo_server.url, "--fast", "--positions", "-o", str(out)]) == 0
    assert "positions" in json.loads(out.read_text().splitlines()[1])


def test_connections_that_never_start_take_no_place(make_client) -> None:  # noqa: ANN001
    """Unauthenticated or silent connections cannot fill the live places (the key is checked first)."""
    client: TestClient = make_client(max_live_sessions=1, api_keys=["k1"])
    with client.websocket_connect("/v1/live") as idle:
        with client.websocket_connect("/v1/live") as ws:
            ws.send_text(json.dumps(START | {"api_key": "k1"}))
            assert json.loads(ws.receive_text())["type"] == "header"
            with client.websocket_connect("/v1/live") as stranger:
                stranger.send_text(json.dumps(START | {"api_key": "wrong"}))
                assert ended(stranger, 1008)["status"] == 401
        idle.close()


def test_live_query_is_exact(make_client) -> None:  # noqa: ANN001
    client: TestClient = make_client()
    for query, fragment in (("?foo=1", "Unknown option 'foo'"), ("?format=bvh", "leave format out or give jsonl"),
                            ("?sede=1", "did you mean 'seed'?"), ("?seed=1_000", "plain digits"),
                            ("?fps=30.0", "plain digits"), ("?model=", "'model' is empty"),
                            ("?positions=maybe", "positions must be true or false")):
        with client.websocket_connect("/v1/live" + query) as ws:
            message = ended(ws, 1003)
            assert message["status"] == 400 and fragment in message["detail"], message
    with client.websocket_connect("/v1/live?positions=yes&seed=1") as ws:  # the words /v1/gestures takes for true
        ws.send_text(json.dumps(START))
        assert json.loads(ws.receive_text())["type"] == "header"
        ws.send_bytes(np.zeros(32000, "<i2").tobytes())
        ws.send_text(json.dumps({"type": "end"}))
        assert "positions" in json.loads(ws.receive_text())


def test_a_connection_that_never_starts_is_told_what_to_send(make_client, monkeypatch: pytest.MonkeyPatch) -> None:  # noqa: ANN001
    import app.api.live

    monkeypatch.setattr(app.api.live, "START_TIMEOUT_SECONDS", 0.3)
    with make_client().websocket_connect("/v1/live") as ws:
        message = ended(ws, 1008)  # a policy, as for a session that goes quiet
    assert (message["status"], message["code"]) == (408, "idle")
    assert message["detail"].startswith("no start message within 0.3 s; send it at once after connecting")
    assert '{"type": "start", "sample_rate": 16000' in message["detail"]


def test_a_session_with_less_than_one_frame_of_audio_is_refused_as_an_upload_is(make_client) -> None:  # noqa: ANN001
    client: TestClient = make_client()
    for samples in (0, 1, 799):
        with client.websocket_connect("/v1/live?seed=1") as ws:
            ws.send_text(json.dumps(START))
            assert json.loads(ws.receive_text())["type"] == "header"
            ws.send_bytes(np.zeros(samples, "<i2").tobytes() + b"\x00")  # and a stray half sample
            ws.send_text(json.dumps({"type": "end"}))
            message = ended(ws, 1003)
        assert (message["status"], message["code"]) == (422, "invalid-audio")
        assert message["detail"].startswith(f"The session ended after {samples / 16:.2f} ms of audio; the shortest")
    with client.websocket_connect("/v1/live?seed=1") as ws:  # one frame's worth is enough
        ws.send_text(json.dumps(START))
        assert json.loads(ws.receive_text())["type"] == "header"
        ws.send_bytes(np.zeros(800, "<i2").tobytes())
        ws.send_text(json.dumps({"type": "end"}))
        messages = [json.loads(ws.receive_text()) for _ in range(2)]
    assert messages[-1] == {"type": "end", "frame_count": 1, "words": 0}


def test_a_websocket_at_a_path_without_one_is_a_404_problem(make_client) -> None:  # noqa: ANN001
    from starlette.testclient import WebSocketDenialResponse

    client: TestClient = make_client()
    with pytest.raises(WebSocketDenialResponse) as denied:
        with client.websocket_connect("/v1/lives"):
            pass
    assert denied.value.status_code == 404 and denied.value.headers["content-type"] == "application/problem+json"
    assert denied.value.json()["detail"] == "There is no WebSocket at /v1/lives; live input is at /v1/live."
    with client.websocket_connect("/v1/live") as ws:  # the real one is still found first
        ws.send_text(json.dumps(START))
        assert json.loads(ws.receive_text())["type"] == "header"
