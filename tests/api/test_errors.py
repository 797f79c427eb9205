"""Errors and limits: every 4xx/5xx is problem+json, bad input never gives a 5xx, limits stop early."""

from __future__ import annotations

import httpx
import pytest

from tests.api.conftest import SERVER_ENV, AppFactory, speech_wav, words_json

PROBLEM = "application/problem+json"


def assert_problem(response: httpx.Response, status: int, code: str) -> dict:
    assert response.status_code == status, response.text
    assert response.headers["content-type"] == PROBLEM
    body = response.json()
    assert body["status"] == status and body["code"] == code
    assert body["type"].endswith(code) and body["title"] and body["detail"]
    assert body["request_id"] == response.headers["X-Request-ID"]
    # RFC 9457's instance: which request the problem is about; a request line the HTTP parser refused has none.
    path = response.request.url.path  # shortened past 256 characters: a 60-KB id need not come back
    assert body.get("instance") == (None if code == "bad-http" else path if len(path) <= 256 else path[:256] + "…")
    return body


def test_errors_invalid_audio_is_422(http: httpx.Client) -> None:
    response = http.post("/v1/gestures", files={"audio": ("x.wav", b"not a wav file at all", "audio/wav")})
    assert_problem(response, 422, "invalid-audio")


def test_errors_missing_audio_is_422_with_field(http: httpx.Client) -> None:
    response = http.post("/v1/gestures", files={"transcript": ("t.json", b"[]", "application/json")})
    body = assert_problem(response, 422, "invalid-request")
    assert body["errors"][0]["loc"] == ["body", "audio"]


def test_errors_not_multipart_is_415(http: httpx.Client) -> None:
    assert_problem(http.post("/v1/gestures", content=b"{}", headers={"content-type": "application/json"}),
                   415, "unsupported-media-type")


@pytest.mark.parametrize("params", [{"format": "mp4"}, {"fps": 25}, {"seed": -1}, {"rotation": "matrix"},
                                    {"positions": "maybe"}, {"seed": 2**32}])
def test_errors_bad_query_is_422_problem(http: httpx.Client, wav_2s: bytes, params: dict) -> None:
    response = http.post("/v1/gestures", files={"audio": ("s.wav", wav_2s, "audio/wav")}, params=params)
    body = assert_problem(response, 422, "invalid-request")
    assert [e["loc"] for e in body["errors"]] == [["query", *params]]  # once, though two dependencies read it
    assert body["detail"].count(f"query.{next(iter(params))}:") == 1


@pytest.mark.parametrize(("params", "fragment"), [
    ({"seed": "1_000"}, "Give 'seed' in plain digits (like 42), not '1_000'"),
    ({"seed": " 5"}, "Give 'seed' in plain digits"),
    ({"fps": "30.0"}, "Give 'fps' in plain digits (like 42), not '30.0'"),
    ({"model": ""}, "'model' is empty; name a bundle (GET /v1/models), or leave model out for the default"),
])
def test_errors_query_numbers_are_plain_digits_and_names_not_empty(http: httpx.Client, wav_2s: bytes,
                                                                   params: dict, fragment: str) -> None:
    """int() and pydantic read "1_000", " 5" and "30.0" as numbers; a client that sends them has a formatting bug."""
    for path in ("/v1/gestures", "/v1/jobs"):
        response = http.post(path, files={"audio": ("s.wav", wav_2s, "audio/wav")}, params=params)
        body = assert_problem(response, 422, "invalid-request")
        assert fragment in body["errors"][0]["msg"], (path, body)
    if "seed" in params:
        assert "plain digits" in http.get("/v1/jobs", params={"limit": params["seed"]}).json()["detail"]


@pytest.mark.parametrize("duration", ["1_0", " 10", "inf", "0x10"])
def test_errors_transcript_duration_is_a_plain_decimal(http: httpx.Client, duration: str) -> None:
    response = http.post("/v1/transcripts", params={"duration": duration}, content=b'[{"word": "a", "start": 0.1, "end": 0.2}]')
    body = assert_problem(response, 422, "invalid-request")
    assert f"Give 'duration' as a plain decimal number of seconds (like 12.5), not '{duration}'" in body["detail"]
    assert http.post("/v1/transcripts", params={"duration": "1e1"}, content=b"[]").status_code == 200


def test_errors_repeated_query_option_is_422_not_last_wins(http: httpx.Client, wav_2s: bytes) -> None:
    response = http.post("/v1/gestures", files={"audio": ("s.wav", wav_2s, "audio/wav")},
                         params=[("seed", "1"), ("format", "json"), ("seed", "2")])
    body = assert_problem(response, 422, "invalid-request")
    assert [e["loc"] for e in body["errors"]] == [["query", "seed"]]
    assert "once" in body["errors"][0]["msg"]


def test_errors_misspelt_query_option_is_422_not_ignored(http: httpx.Client, wav_2s: bytes) -> None:
    response = http.post("/v1/gestures", files={"audio": ("s.wav", wav_2s, "audio/wav")},
                         params=[("Format", "json"), ("sede", "1")])
    body = assert_problem(response, 422, "invalid-request")
    assert [e["loc"] for e in body["errors"]] == [["query", "Format"], ["query", "sede"]]
    assert "did you mean 'format'?" in body["errors"][0]["msg"] and "did you mean 'seed'?" in body["errors"][1]["msg"]
    assert ".." not in body["detail"]


def test_errors_utf16_transcript_in_a_text_field_is_read(http: httpx.Client, wav_2s: bytes) -> None:
    """curl -F 'transcript=<words.TextGrid' sends a UTF-16 TextGrid (Praat's choice for non-ASCII) as a field."""
    words = '[{"word": "héllo", "start": 0.2, "end": 0.6}]'.encode("utf-16")
    response = http.post("/v1/gestures", params={"format": "json"},
                         files={"audio": ("s.wav", wav_2s, "audio/wav"), "transcript": (None, words)})
    assert response.status_code == 200, response.text
    assert response.headers["X-Gesture-Transcript"] == "service-json"


def test_errors_invalid_transcript_is_422(http: httpx.Client, wav_2s: bytes) -> None:
    response = http.post("/v1/gestures", files={"audio": ("s.wav", wav_2s, "audio/wav"),
                                                "transcript": ("t.json", b"[{\"word\": 3", "application/json")})
    assert_problem(response, 422, "invalid-transcript")


def test_errors_upload_over_content_length_limit_is_413(http: httpx.Client) -> None:
    limit = int(SERVER_ENV["GESTURE_MAX_UPLOAD_BYTES"])
    big = b"\0" * (limit + 1)
    response = http.post("/v1/gestures", files={"audio": ("s.wav", big, "audio/wav")})
    body = assert_problem(response, 413, "over-limit")
    assert body["limit"] == limit


def test_errors_chunked_upload_counted_while_streaming_is_413(http: httpx.Client) -> None:
    limit = int(SERVER_ENV["GESTURE_MAX_UPLOAD_BYTES"])
    chunk = b"x" * 65536

    def body():  # a generator: sent chunked, without Content-Length, so the middleware must count bytes
        yield b"--abc\r\nContent-Disposition: form-data; name=\"audio\"; filename=\"a.wav\"\r\n\r\n"
        for _ in range(limit // len(chunk) + 2):
            yield chunk

    response = http.post("/v1/gestures", content=body(),
                         headers={"content-type": "multipart/form-data; boundary=abc"})
    body_json = assert_problem(response, 413, "over-limit")
    assert body_json["limit"] == limit


def test_errors_body_limit_rejects_before_parsing(make_client: AppFactory) -> None:
    """In-process: the 413 comes from the byte counter even when no Content-Length is sent."""
    client = make_client(max_upload_bytes=10_000)
    response = client.post("/v1/gestures", content=iter([b"x" * 6000, b"x" * 6000]),
                           headers={"content-type": "multipart/form-data; boundary=abc"})
    assert "content-length" not in response.request.headers
    assert_problem(response, 413, "over-limit")


def test_errors_audio_too_long_is_413(http: httpx.Client) -> None:
    wav = speech_wav(float(SERVER_ENV["GESTURE_MAX_AUDIO_SECONDS"]) + 1, rate=8000)
    response = http.post("/v1/gestures", files={"audio": ("s.wav", wav, "audio/wav")})
    assert_problem(response, 413, "over-limit")


def test_errors_too_many_words_is_413(http: httpx.Client) -> None:
    words = int(SERVER_ENV["GESTURE_MAX_WORDS"]) + 1
    response = http.post("/v1/gestures", files={"audio": ("s.wav", speech_wav(5.0), "audio/wav")},
                         data={"transcript": words_json(words, 5.0)})
    body = assert_problem(response, 413, "over-limit")
    assert str(words) in body["detail"]


def test_errors_unknown_route_and_method_are_problems(http: httpx.Client) -> None:
    assert_problem(http.get("/v1/nothing"), 404, "not-found")
    wrong = http.delete("/v1/models")
    assert_problem(wrong, 405, "method-not-allowed")
    assert wrong.headers["Allow"] == "GET, HEAD" and "use GET, HEAD" in wrong.json()["detail"]  # HEAD is served too
    assert http.head("/v1/models").status_code == 200
    assert http.get("/v1/jobs/x/cancel").headers["Allow"] == "POST"


def test_errors_request_id_echoed_or_made(http: httpx.Client) -> None:
    assert http.get("/health/live", headers={"X-Request-ID": "abc-123"}).headers["X-Request-ID"] == "abc-123"
    made = http.get("/health/live", headers={"X-Request-ID": "bad id\twith spaces"}).headers["X-Request-ID"]
    assert made != "bad id\twith spaces" and len(made) == 32
    assert len(http.get("/health/live").headers["X-Request-ID"]) == 32


def test_errors_api_key_required_when_configured(make_client: AppFactory, wav_2s: bytes) -> None:
    client = make_client(api_keys=["s3cret"])
    missing = client.get("/v1/models")
    assert_problem(missing, 401, "unauthorized")
    assert missing.headers["WWW-Authenticate"].startswith("Bearer")
    wrong = client.get("/v1/models", headers={"Authorization": "Bearer nope"})
    assert 'error="invalid_token"' in wrong.headers["WWW-Authenticate"]
    assert client.get("/v1/models", headers={"Authorization": "Bearer s3cret"}).status_code == 200
    # Health and readiness stay open for the orchestrator.
    assert client.get("/health/live").status_code == 200
    assert client.get("/health/ready").status_code == 200


def test_errors_cors_exposes_headers(make_client: AppFactory) -> None:
    client = make_client(cors_origins=["https://agent.example"])
    response = client.get("/health/live", headers={"Origin": "https://agent.example"})
    assert response.headers["access-control-allow-origin"] == "https://agent.example"
    exposed = response.headers["access-control-expose-headers"]
    assert all(h in exposed for h in ("Location", "Retry-After", "X-Request-ID"))


def test_errors_two_audio_parts_are_refused(http: httpx.Client, wav_2s: bytes) -> None:
    files = [("audio", ("a.wav", wav_2s, "audio/wav")), ("audio", ("b.wav", wav_2s, "audio/wav"))]
    problem = assert_problem(http.post("/v1/gestures", files=files), 422, "invalid-request")
    assert "one 'audio' part" in problem["detail"]


def test_errors_many_parts_are_refused_pointing_to_jobs(http: httpx.Client, wav_2s: bytes) -> None:
    files = [("audio", (f"{i}.wav", wav_2s[:64], "audio/wav")) for i in range(5)]
    problem = assert_problem(http.post("/v1/gestures", files=files), 400, "bad-request")
    assert problem["detail"] == ("The request has more than 4 parts; it takes one 'audio' file and at most one "
                                 "'transcript' (file or text). Send several recordings as a batch job (POST /v1/jobs).")
