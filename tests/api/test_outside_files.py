"""Files as outside tools and careless clients send them, through a real server: each a clear 4xx or a 200,
never a 500, and the next request served."""

from __future__ import annotations

import httpx

from tests.api.test_errors import assert_problem

SURROGATE = b'[{"word": "\\ud83d", "start": 0.5, "end": 1.0}]'  # an emoji cut in two by a JavaScript tool


def test_half_a_utf16_pair_is_never_a_500(http: httpx.Client, wav_2s: bytes) -> None:
    for fmt in ("bvh", "json", "jsonl", "sse"):
        response = http.post("/v1/gestures", params={"format": fmt}, files={"audio": ("s.wav", wav_2s),
                                                                          "transcript": ("t.json", SURROGATE)})
        assert response.status_code == 200, (fmt, response.text)
    assert http.post("/v1/gestures", files={"audio": ("s.wav", wav_2s)},
                     data={"transcript": SURROGATE.decode()}).status_code == 200
    words = http.post("/v1/transcripts", content=SURROGATE).json()["words"]
    assert words == [{"word": "\ufffd", "start": 0.5, "end": 1.0}]
    reversed_times = b'[{"word": "\\ud83d", "start": 5, "end": 2}]'  # a 422 whose detail quotes the word
    detail = assert_problem(http.post("/v1/transcripts", content=reversed_times), 422, "invalid-transcript")["detail"]
    assert "ends before it starts" in detail


def test_unknown_and_repeated_parts_are_named(http: httpx.Client, wav_2s: bytes) -> None:
    words = b'[{"word": "hi", "start": 0.5, "end": 1.0}]'
    misnamed = http.post("/v1/gestures", files={"audio": ("s.wav", wav_2s), "words": ("t.json", words)})
    body = assert_problem(misnamed, 422, "invalid-request")
    assert body["errors"][0]["loc"] == ["body", "words"] and "'transcript'" in body["errors"][0]["msg"]
    twice = http.post("/v1/gestures", files=[("audio", ("s.wav", wav_2s)), ("transcript", ("a.json", words)),
                                             ("transcript", ("b.json", words))])
    assert "Send one 'transcript' part" in assert_problem(twice, 422, "invalid-request")["errors"][0]["msg"]
    assert http.post("/v1/gestures", files={"audio": ("s.wav", wav_2s)}).status_code == 200


def test_transcripts_endpoint_takes_the_gestures_form_too(http: httpx.Client, wav_2s: bytes) -> None:
    words = b"0.5\t1.0\thello\n"
    as_file = http.post("/v1/transcripts", files={"transcript": ("t.tsv", words)}).json()
    as_field = http.post("/v1/transcripts", files={"transcript": (None, words.decode())}).json()  # a text field
    assert as_file["words"] == as_field["words"] == [{"word": "hello", "start": 0.5, "end": 1.0}]
    with_audio = http.post("/v1/transcripts", files={"transcript": ("t.tsv", words), "audio": ("s.wav", b"RIFF")})
    assert "?duration=" in assert_problem(with_audio, 422, "invalid-request")["errors"][0]["msg"]
    nan = http.post("/v1/transcripts", params={"duration": "nan"}, content=words)
    assert "plain decimal number of seconds" in assert_problem(nan, 422, "invalid-request")["errors"][0]["msg"]


def test_options_a_bvh_cannot_hold_are_refused(http: httpx.Client, wav_2s: bytes) -> None:
    files = {"audio": ("s.wav", wav_2s)}
    for params in ({"rotation": "quaternion"}, {"rotation": "expmap"}, {"positions": "true"}):
        response = http.post("/v1/gestures", params={"format": "bvh", **params}, files=files)
        assert "a BVH always holds Euler angles" in assert_problem(response, 422, "invalid-options")["detail"]
    assert http.post("/v1/gestures", params={"format": "bvh", "rotation": "euler"}, files=files).status_code == 200


def test_a_compressed_body_is_a_415_that_says_to_send_it_plain(http: httpx.Client, wav_2s: bytes) -> None:
    """curl --compressed-request-style clients gzip the body; the service does not decode it (RFC 9110 §8.4.1)."""
    import gzip

    request = http.build_request("POST", "/v1/gestures", files={"audio": ("s.wav", wav_2s, "audio/wav")})
    body = gzip.compress(request.read())
    response = http.post("/v1/gestures", content=body, headers={"Content-Type": request.headers["content-type"],
                                                                  "Content-Encoding": "gzip"})
    problem = assert_problem(response, 415, "unsupported-media-type")
    assert response.headers["accept-encoding"] == "identity"  # RFC 9110 §15.5.16: what the server takes
    assert "Content-Encoding 'gzip'" in problem["detail"] and "uncompressed" in problem["detail"]
    plain = http.post("/v1/gestures", files={"audio": ("s.wav", wav_2s, "audio/wav")},
                      headers={"Content-Encoding": "identity"})
    assert plain.status_code == 200


TSV = "0.10\t0.40\t{}\n0.50\t0.90\t{}\n"


def test_a_declared_charset_is_how_the_transcript_is_read(http: httpx.Client, wav_2s: bytes) -> None:
    """Shift_JIS, GBK, Windows-1251 and BOM-less UTF-16 declared in the Content-Type are read so (they came
    out as Latin-1 garbage, or were refused); UTF-8 labelled ISO-8859-1, as some HTTP libraries label any
    text, is still UTF-8; an unknown or wrong charset says so."""
    for charset, first, second in (("shift_jis", "こんにちは", "世界"), ("gbk", "你好", "世界"),
                                   ("windows-1251", "Привет", "мир"), ("utf-16le", "héllo", "wörld"),
                                   ("iso-8859-1", "héllo", "wörld")):
        data = TSV.format(first, second).encode("utf-8" if charset == "iso-8859-1" else charset)
        content_type = f"text/tab-separated-values; charset={charset}"
        read = http.post("/v1/transcripts", content=data, headers={"Content-Type": content_type})
        assert [w["word"] for w in read.json()["words"]] == [first, second], (charset, read.text)
        motion = http.post("/v1/gestures", params={"format": "json", "seed": 1},
                           files={"audio": ("s.wav", wav_2s), "transcript": ("w.tsv", data, content_type)})
        assert motion.status_code == 200 and motion.json()["transcript"]["words"] == 2, charset
    for charset, said in (("klingon", "not an encoding this service knows"), ("rot13", "not a text encoding"),
                          ("shift_jis", "byte 0 is not shift_jis")):
        data = b"\x80\x80" + TSV.format("a", "b").encode() if charset == "shift_jis" else TSV.format("a", "b").encode()
        refused = http.post("/v1/transcripts", content=data, headers={"Content-Type": f"text/plain; charset={charset}"})
        assert said in assert_problem(refused, 422, "invalid-transcript")["detail"]


def test_a_file_part_named_only_by_filename_star_is_a_file(http: httpx.Client, wav_2s: bytes) -> None:
    """RFC 5987's filename*= alone (RFC 7578 says forms do not use it; some clients do): the audio is read."""
    boundary = "b0undary"
    body = (f"--{boundary}\r\nContent-Disposition: form-data; name=\"audio\"; filename*=UTF-8''sp%C3%A9ech.wav\r\n"
            "Content-Type: audio/wav\r\n\r\n").encode() + wav_2s + f"\r\n--{boundary}--\r\n".encode()
    response = http.post("/v1/gestures", content=body,
                         headers={"Content-Type": f"multipart/form-data; boundary={boundary}"})
    assert response.status_code == 200, response.text
    job = http.post("/v1/jobs", content=b"This is a multi-part message in MIME format.\r\n" + body,  # and a preamble
                    headers={"Content-Type": f"multipart/form-data; boundary={boundary}"})
    assert job.status_code == 202 and [i["name"] for i in job.json()["items"]] == ["spéech"], job.text
