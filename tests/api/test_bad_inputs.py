"""A corpus of bad requests through the real server: each is a 4xx problem+json whose detail says what to
change, and the request after it is served normally. WAV, multipart, every transcript format, query, HTTP."""

from __future__ import annotations

import io
import json
import struct
from typing import Any

import httpx
import numpy as np
import pytest
import soundfile as sf

from tests.api.conftest import Server, speech_wav
from tests.api.test_errors import assert_problem

GOOD = speech_wav(2.0)


def _wav(samples: np.ndarray, rate: int = 16000, subtype: str = "PCM_16", fmt: str = "WAV") -> bytes:
    buffer = io.BytesIO()
    sf.write(buffer, samples, rate, subtype=subtype, format=fmt)
    return buffer.getvalue()


def _riff(fmt_chunk: bytes, data: bytes = b"\0\0" * 100) -> bytes:
    body = b"WAVE" + b"fmt " + struct.pack("<I", len(fmt_chunk)) + fmt_chunk + b"data" + struct.pack("<I", len(data)) + data
    return b"RIFF" + struct.pack("<I", len(body)) + body


def _pcm_fmt(tag: int = 1, channels: int = 1, rate: int = 16000, bits: int = 16) -> bytes:
    align = channels * bits // 8
    return struct.pack("<HHIIHH", tag, channels, rate, rate * align, align, bits)


WAVS: dict[str, bytes] = {
    "empty": b"",
    "text": b"hello, this is not audio at all",
    "json-in-audio": b'[{"word": "hi", "start": 0, "end": 1}]',
    "mp3": b"ID3\x04\x00\x00\x00\x00\x00\x00" + b"\xff\xfb" * 200,
    "flac": b"fLaC\x00\x00\x00\x22" + b"\0" * 200,
    "ogg": b"OggS\x00\x02" + b"\0" * 200,
    "mp4": b"\0\0\0\x20ftypM4A " + b"\0" * 200,
    "webm": b"\x1a\x45\xdf\xa3" + b"\0" * 200,
    "aiff": _wav(np.zeros(1600, np.float32), fmt="AIFF"),
    "riff-avi": b"RIFF\x00\x01\x00\x00AVI LIST" + b"\0" * 100,
    "riff-only": b"RIFF",
    "header-cut": GOOD[:30],
    "samples-cut": _riff(_pcm_fmt())[:-150],
    "no-samples": _riff(_pcm_fmt(), b""),
    "codec-gsm": _riff(struct.pack("<HHIIHH", 0x31, 1, 8000, 1625, 65, 0) + b"\x02\x00\x40\x01"),
    "rate-4k": _riff(_pcm_fmt(rate=4000)),
    "rate-200k": _riff(_pcm_fmt(rate=200000)),
    "channels-0": _riff(_pcm_fmt(channels=0)),
    "channels-16": _wav(np.zeros((1600, 16), np.float32)),
    "nan-float": _wav(np.full(1600, np.nan, np.float32), subtype="FLOAT"),
    "inf-float": _wav(np.full(1600, np.inf, np.float32), subtype="FLOAT"),
    "huge-float": _wav(np.full(1600, 1e19, np.float32), subtype="FLOAT"),
    "one-sample": _wav(np.zeros(1, np.float32), subtype="FLOAT"),
    "too-long": speech_wav(41.0, rate=8000),  # the test server allows 40 s
    "bits-7": _riff(_pcm_fmt(bits=7)),
}

TRANSCRIPTS: dict[str, str | bytes] = {
    "json-syntax": '[{"word": "a", "start": 0.1,',
    "json-huge-int": '[{"word": "a", "start": ' + "9" * 5000 + ', "end": 1}]',
    "json-deep": "[" * 100_000 + "]" * 100_000,
    "service-reversed": '[{"word": "a", "start": 1.5, "end": 0.5}]',
    "service-negative": '[{"word": "a", "start": -1, "end": 0.5}]',
    "service-overlap": '[{"word": "a", "start": 0.1, "end": 1.0}, {"word": "b", "start": 0.5, "end": 1.5}]',
    "service-after-audio": '[{"word": "a", "start": 5, "end": 6}]',
    "service-string-time": '[{"word": "a", "start": "soon", "end": 1}]',
    "service-bool-time": '[{"word": "a", "start": true, "end": 1}]',
    "service-null-word": '[{"word": null, "start": 0.1, "end": 0.2}]',
    "service-nan": '[{"word": "a", "start": NaN, "end": 1}]',
    "google-no-words": '{"results": [{"alternatives": [{"transcript": "hi", "words": "nope"}]}]}',
    "google-bad-time": '{"results": [{"alternatives": [{"words": [{"word": "a", "start_time": "x", "end_time": "1s"}]}]}]}',
    "gentle-bad": '{"transcript": "a", "words": [{"word": "a", "alignedWord": "a", "case": "success", "start": "early", "end": 1}]}',
    "whisper-bad": '{"text": "a", "segments": [{"words": [{"word": "a", "start": [], "end": 1}]}]}',
    "aws-bad": '{"results": {"items": [{"type": "pronunciation", "start_time": "x", "end_time": "1", '
               '"alternatives": [{"content": "a"}]}]}}',
    "deepgram-bad": '{"results": {"channels": [{"alternatives": [{"words": [{"word": "a", "start": "x", "end": 1}]}]}]}}',
    "assemblyai-huge": '{"words": [{"text": "a", "start": ' + "9" * 400 + ', "end": 900}]}',
    "revai-bad": '{"monologues": [{"elements": [{"type": "text", "value": "a", "ts": "x", "end_ts": 1}]}]}',
    "textgrid-cut": 'File type = "ooTextFile"\nObject class = "TextGrid"\n\nxmin = 0\nxmax = 2\ntiers? <exists>\nsize = 1\n',
    "textgrid-binary": "ooBinaryFile\x00TextGrid",
    "srt-phrases": "1\n00:00:00,000 --> 00:00:01,500\nhello there my friend\n",
    "vtt-phrases": "WEBVTT\n\n00:00.000 --> 00:01.500\nhello there my friend\n",
    "tsv-comma": "0,1\t0,4\thello\n",
    "tsv-garbage": "this is prose, not a transcript with times\n",
    "tsv-bad-line": "0.1\t0.4\thello\nnot a line\n",
    "utf-16-garbage": "\ufeff\x00\x01\x02".encode("utf-16"),
    "binary": bytes(range(256)) * 4,
    # One "word" of 500,000 symbols: the text encoder's tokenizer would make a token of each (seconds of CPU, a GB).
    "srt-giant-word": "1\n00:00:00,000 --> 00:00:01,500\n" + "<" * 500_000 + "\n",
    "too-many-words": json.dumps([{"word": "w", "start": i * 0.03, "end": i * 0.03 + 0.02} for i in range(51)]),
}

QUERIES: dict[str, dict[str, Any]] = {
    "format-mp4": {"format": "mp4"}, "fps-25": {"fps": 25}, "seed-negative": {"seed": -1},
    "seed-too-big": {"seed": 2**32}, "seed-text": {"seed": "seven"}, "rotation-matrix": {"rotation": "matrix"},
    "positions-maybe": {"positions": "maybe"}, "model-missing": {"model": "nope"}, "model-long": {"model": "m" * 300},
}


@pytest.fixture
def after(http: httpx.Client):  # type: ignore[no-untyped-def]
    """Every bad request is followed by a good one, which must be served normally."""
    yield
    ok = http.post("/v1/gestures", files={"audio": ("s.wav", GOOD)}, params={"seed": 1})
    assert ok.status_code == 200 and ok.text.startswith("HIERARCHY")


def _check(response: httpx.Response) -> dict:
    assert 400 <= response.status_code < 500, (response.status_code, response.text[:300])
    body = assert_problem(response, response.status_code, response.json()["code"])
    assert len(body["detail"]) > 20
    return body


@pytest.mark.parametrize("name", list(WAVS))
def test_bad_wav(http: httpx.Client, after: None, name: str) -> None:
    body = _check(http.post("/v1/gestures", files={"audio": ("s.wav", WAVS[name], "audio/wav")}))
    assert body["code"] in ("invalid-audio", "over-limit")


@pytest.mark.parametrize("name", list(TRANSCRIPTS))
def test_bad_transcript(http: httpx.Client, after: None, name: str) -> None:
    files = {"audio": ("s.wav", GOOD, "audio/wav"), "transcript": ("t", TRANSCRIPTS[name], "text/plain")}
    body = _check(http.post("/v1/gestures", files=files))
    assert body["code"] in ("invalid-transcript", "over-limit")


@pytest.mark.parametrize("name", list(QUERIES))
def test_bad_query(http: httpx.Client, after: None, name: str) -> None:
    _check(http.post("/v1/gestures", files={"audio": ("s.wav", GOOD)}, params=QUERIES[name]))


MULTIPART: dict[str, dict[str, Any]] = {
    "no-audio": {"files": {"transcript": ("t.json", b"[]")}},
    "audio-as-text-field": {"data": {"audio": "RIFF...."}, "files": {"transcript": ("t.json", b"[]")}},
    "two-audio-parts": {"files": [("audio", ("a.wav", GOOD)), ("audio", ("b.wav", GOOD))]},
    "two-transcripts": {"files": [("audio", ("a.wav", GOOD)), ("transcript", ("a", b"[]")), ("transcript", ("b", b"[]"))]},
    "json-body": {"content": b'{"audio": "x"}', "headers": {"content-type": "application/json"}},
    "urlencoded": {"data": {"audio": "x"}},
    "no-boundary": {"content": b"--x\r\n", "headers": {"content-type": "multipart/form-data"}},
    "broken-multipart": {"content": b"--b\r\nContent-Disposition: form-data; name=\"audio\"\r\n\r\nabc",
                         "headers": {"content-type": "multipart/form-data; boundary=b"}},
    "too-many-fields": {"files": {"audio": ("a.wav", GOOD)}, "data": {f"f{i}": "x" for i in range(10)}},
    "boundary-of-257": {"content": b"--" + b"b" * 257 + b"\r\n", "headers": {
        "content-type": "multipart/form-data; boundary=" + "b" * 257}},
    "boundary-of-71": {"content": b"--" + b"b" * 71 + b"\r\n", "headers": {
        "content-type": "multipart/form-data; boundary=" + "b" * 71}},
    "no-closing-boundary": {"content": b'--b\r\nContent-Disposition: form-data; name="audio"; filename="a.wav"\r\n\r\n'
                            + GOOD, "headers": {"content-type": "multipart/form-data; boundary=b"}},
    "over-body-limit": {"files": {"audio": ("a.wav", b"RIFF" + b"\0" * (3 * 1024 * 1024 + 10))}},
}


@pytest.mark.parametrize("name", list(MULTIPART))
def test_bad_multipart(http: httpx.Client, after: None, name: str) -> None:
    _check(http.post("/v1/gestures", **MULTIPART[name]))


HTTP: dict[str, tuple[str, str, dict[str, Any]]] = {
    "unknown-path": ("GET", "/v1/nothing", {}),
    "wrong-method": ("DELETE", "/v1/gestures", {}),
    "made-up-method": ("BREW", "/v1/models", {}),
    "trailing-slash": ("GET", "/v1/models/", {}),
    "unknown-model": ("GET", "/v1/models/nope", {}),
    "accept-xml": ("POST", "/v1/gestures", {"files": {"audio": ("a.wav", GOOD)}, "headers": {"Accept": "application/xml"}}),
    "unknown-job": ("GET", "/v1/jobs/" + "0" * 32, {}),
    "job-id-garbage": ("GET", "/v1/jobs/..%2f..%2fetc", {}),
    "job-without-audio": ("POST", "/v1/jobs", {"files": {"transcript": ("a.json", b"[]")}}),
    "job-bad-key": ("POST", "/v1/jobs", {"files": {"audio": ("a.wav", GOOD)}, "headers": {"Idempotency-Key": "a b"}}),
    "job-list-bad-status": ("GET", "/v1/jobs?status=done", {}),
    "job-list-bad-limit": ("GET", "/v1/jobs?limit=0", {}),
    "job-part-never-closed": ("POST", "/v1/jobs", {"content": (
        b'--b\r\nContent-Disposition: form-data; name="audio"; filename="a.wav"\r\n\r\n' + GOOD
        + b'\r\n--b\r\nContent-Disposition: form-data; name="audio"; filename="b.wav"\r\n\r\n' + GOOD),
        "headers": {"content-type": "multipart/form-data; boundary=b"}}),
    "live-over-plain-http": ("GET", "/v1/live", {}),
    "job-boundary-of-71": ("POST", "/v1/jobs", {"content": b"--" + b"b" * 71 + b"--\r\n", "headers": {
        "content-type": "multipart/form-data; boundary=" + "b" * 71}}),
    "query-key-of-60-kb": ("GET", "/v1/jobs?" + "k" * 60_000 + "=1", {}),
    "job-id-of-60-kb": ("GET", "/v1/jobs/" + "j" * 60_000, {}),
    "model-name-of-60-kb": ("GET", "/v1/models/" + "m" * 60_000, {}),
    "model-query-of-60-kb": ("POST", "/v1/gestures?model=" + "m" * 60_000, {"files": {"audio": ("a.wav", GOOD)}}),
}


@pytest.mark.parametrize("name", list(HTTP))
def test_bad_http(http: httpx.Client, after: None, name: str) -> None:
    method, path, options = HTTP[name]
    response = http.request(method, path, **options)
    _check(response)
    assert len(response.content) < 4096  # what the client sent is not echoed back at length


def test_media_types_are_case_insensitive(http: httpx.Client, wav_2s: bytes) -> None:
    body, content_type = _form({"audio": ("a.wav", wav_2s)})
    upper = content_type.replace("multipart/form-data", "Multipart/Form-Data")
    assert http.post("/v1/gestures", content=body, headers={"content-type": upper}).status_code == 200
    assert http.post("/v1/jobs", content=body, headers={"content-type": upper}).status_code == 202
    body, content_type = _form({"transcript": ("w.tsv", b"0.1\t0.5\thello\n")})
    upper = content_type.replace("multipart/form-data", "MULTIPART/FORM-DATA")
    read = http.post("/v1/transcripts", content=body, headers={"content-type": upper})
    assert read.status_code == 200 and read.json()["words"][0]["word"] == "hello"


def _form(files: dict) -> tuple[bytes, str]:
    request = httpx.Request("POST", "http://x/", files=files)
    return request.read(), request.headers["content-type"]


def test_every_log_line_is_json_after_malformed_bodies(server: Server, http: httpx.Client) -> None:
    for name in ("broken-multipart", "no-boundary", "boundary-of-257", "no-closing-boundary"):
        http.post("/v1/gestures", **MULTIPART[name])
    for line in server.logs().splitlines():
        json.loads(line)  # python-multipart's warnings included: no bare text on stderr


def test_the_corpus_is_large() -> None:
    assert len(WAVS) + len(TRANSCRIPTS) + len(QUERIES) + len(MULTIPART) + len(HTTP) >= 60


@pytest.mark.parametrize("path", ["/v1/gestures", "/v1/jobs", "/v1/transcripts"])
def test_a_boundary_longer_than_70_characters_is_named(http: httpx.Client, path: str) -> None:
    headers = {"content-type": "multipart/form-data; boundary=" + "b" * 71}
    body = assert_problem(http.post(path, content=b"--" + b"b" * 71 + b"--\r\n", headers=headers), 400, "bad-request")
    assert "RFC 2046 allows at most 70" in body["detail"]
