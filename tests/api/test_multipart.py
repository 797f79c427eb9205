"""app.api.multipart reads bodies as Starlette's form parser does (differentially tested), in memory."""

from __future__ import annotations

import asyncio

import httpx
import pytest
from starlette.datastructures import Headers, UploadFile
from starlette.formparsers import MultiPartException, MultiPartParser

from app.api.multipart import FieldTooLarge, MultipartError, parse_multipart, text_of


def starlette_form(body: bytes, content_type: str) -> list[tuple[str, str | None, bytes]]:
    async def stream():  # noqa: ANN202
        for i in range(0, len(body), 7):  # small chunks: boundaries split across writes
            yield body[i : i + 7]

    async def run() -> list[tuple[str, str | None, bytes]]:
        form = await MultiPartParser(Headers({"content-type": content_type}), stream(), max_files=5,
                                     max_fields=5).parse()
        out = []
        for name, value in form.multi_items():
            if isinstance(value, UploadFile):
                out.append((name, value.filename, await value.read()))
            else:
                out.append((name, None, value.encode("utf-8")))
        return out

    return asyncio.run(run())


def ours(body: bytes, content_type: str, **limits: int) -> list[tuple[str, str | None, bytes]]:
    parts = parse_multipart(body, content_type, **({"max_files": 5, "max_fields": 5, "max_field_bytes": 1 << 20}
                                                   | limits))
    return [(p.name, p.filename, bytes(p.data) if p.filename is not None else text_of(p, content_type).encode())
            for p in parts]


def encoded(files: dict | list | None = None, data: dict | None = None) -> tuple[bytes, str]:
    request = httpx.Request("POST", "http://x/", files=files, data=data)
    return request.read(), request.headers["content-type"]


@pytest.mark.parametrize("case", [
    {"files": {"audio": ("s.wav", b"RIFF" + bytes(range(256)) * 40)}},
    {"files": {"audio": ("s.wav", b"\r\n--not-a-boundary\r\n" * 9), "transcript": ("w.json", b"[]")}},
    {"files": {"audio": ("süß ä.wav", b"x")}, "data": {"transcript": "hello wörld"}},
    {"files": [("audio", ("", b""))], "data": {"transcript": ""}},
])
def test_parts_match_starlette(case: dict) -> None:
    body, content_type = encoded(case.get("files"), case.get("data"))
    assert ours(body, content_type) == starlette_form(body, content_type)


def test_hand_written_body_with_quoted_names_and_crlf_in_data() -> None:
    content_type = "multipart/form-data; boundary=XyZ"
    body = (b'--XyZ\r\nContent-Disposition: form-data; name="audio"; filename="a \\"b\\".wav"\r\n'
            b"Content-Type: audio/wav\r\n\r\nline1\r\nline2\r\n"
            b'--XyZ\r\ncontent-disposition: form-data; name=transcript\r\n\r\n0.0 1.0 hi\r\n--XyZ--\r\n')
    assert ours(body, content_type) == starlette_form(body, content_type)
    assert ours(body, content_type)[0][2] == b"line1\r\nline2"


@pytest.mark.parametrize(("body", "content_type", "message"), [
    (b"--a\r\n", "multipart/form-data", "Missing boundary"),
    (b'--a\r\nContent-Disposition: form-data\r\n\r\nx\r\n--a--\r\n', "multipart/form-data; boundary=a", '"name"'),
    (b"garbage without any boundary line", "multipart/form-data; boundary=a", "Invalid multipart data"),
])
def test_malformed_bodies_say_why(body: bytes, content_type: str, message: str) -> None:
    with pytest.raises(MultipartError, match=message):
        parse_multipart(body, content_type, max_files=2, max_fields=4, max_field_bytes=100)
    with pytest.raises(MultiPartException, match=message):
        starlette_form(body, content_type)


def test_limits_on_files_fields_and_text_size() -> None:
    body, content_type = encoded([("a", ("1", b"x")), ("b", ("2", b"x")), ("c", ("3", b"x"))])
    with pytest.raises(MultipartError, match="Too many files"):
        parse_multipart(body, content_type, max_files=2, max_fields=4, max_field_bytes=100)
    body, content_type = encoded({"audio": ("s.wav", b"x")}, {"t": "x" * 101})
    with pytest.raises(FieldTooLarge):
        parse_multipart(body, content_type, max_files=2, max_fields=4, max_field_bytes=100)
    long_name = b'--xx\r\nContent-Disposition: form-data; name="audio"; filename="' + b"a" * 5000 + b'"\r\n\r\nx\r\n--xx--\r\n'
    with pytest.raises(MultipartError, match="Maximum header size exceeded; a part's header line may be 4224 bytes at most"):
        parse_multipart(long_name, "multipart/form-data; boundary=xx", max_files=2, max_fields=4, max_field_bytes=100)
    files_are_not_capped = encoded({"audio": ("s.wav", b"x" * 1000)})
    assert len(parse_multipart(*files_are_not_capped, max_files=2, max_fields=4, max_field_bytes=100)[0].data) == 1000


def test_a_preamble_before_the_first_boundary_is_ignored() -> None:
    """RFC 2046 §5.1.1: text before the first boundary is not a part (a MIME tool's "This is a multi-part
    message"), with CRLF or LF before the boundary."""
    body, content_type = encoded({"audio": ("s.wav", b"RIFF" + bytes(100))}, {"transcript": "0\t1\thi"})
    for preamble in (b"This is a multi-part message in MIME format.\r\n", b"\r\n\r\n", b"preamble\n"):
        assert ours(preamble + body, content_type) == ours(body, content_type)


def test_parts_sent_base64_or_quoted_printable_are_refused_by_name() -> None:
    content_type = "multipart/form-data; boundary=b"
    for coding in ("base64", "Quoted-Printable"):
        body = (b'--b\r\nContent-Disposition: form-data; name="audio"; filename="a.wav"\r\n'
                b"Content-Transfer-Encoding: " + coding.encode() + b"\r\n\r\nUklGRg==\r\n--b--\r\n")
        with pytest.raises(MultipartError, match=f"'audio' is sent with Content-Transfer-Encoding: {coding.lower()}"):
            ours(body, content_type)
    for identity in ("binary", "8bit", "7BIT"):
        body = (b'--b\r\nContent-Disposition: form-data; name="audio"; filename="a.wav"\r\n'
                b"Content-Transfer-Encoding: " + identity.encode() + b"\r\n\r\nRIFF\r\n--b--\r\n")
        assert ours(body, content_type) == [("audio", "a.wav", b"RIFF")]


def test_a_charset_that_is_not_ascii_based_does_not_garble_the_part_names() -> None:
    body, content_type = encoded({"transcript": ("w.tsv", b"0\t1\thi")})
    assert ours(body, content_type + "; charset=utf-16") == [("transcript", "w.tsv", b"0\t1\thi")]


def test_a_body_fed_in_pieces_streams_its_files_to_one_spool() -> None:
    """As a job's upload is read: chunk by chunk (boundaries split across chunks), every file part into one
    spooled file that rolls over to disk, read back as windows of it; text fields in memory. One file however
    many parts (each part its own file would take a descriptor each)."""
    import tempfile

    from app.api.multipart import MultipartReader

    audio = bytes(range(256)) * 12_000  # 3 MB
    body, content_type = encoded([("audio", ("a.wav", audio)), ("transcript", ("a.tsv", b"0\t1\thi"))],
                                 {"note": "x"})
    for preamble in (b"", b"a preamble\r\n"):
        spool = tempfile.SpooledTemporaryFile(max_size=1 << 20)
        reader = MultipartReader(content_type, max_files=5, max_fields=5, max_field_bytes=100, spool=spool)
        whole = preamble + body
        for i in range(0, len(whole), 7919):
            reader.feed(whole[i : i + 7919])
        parts = reader.finish()
        assert [(p.name, p.filename) for p in parts] == [("note", None), ("audio", "a.wav"), ("transcript", "a.tsv")]
        assert bytes(parts[0].data) == b"x" and parts[0].file is None
        assert parts[1].file.read() == audio and parts[2].file.read() == b"0\t1\thi"
        assert parts[2].file.seek(0, 2) == 6 and parts[1].file.seek(0) == 0 and parts[1].file.read(5) == audio[:5]
        assert spool._rolled  # the 3 MB went to disk
        reader.close()
        assert spool.closed


def test_a_body_cut_short_in_pieces_is_said_to_be_cut_short() -> None:
    from app.api.multipart import MultipartReader

    body, content_type = encoded({"audio": ("a.wav", b"RIFF" * 1000)})
    reader = MultipartReader(content_type, max_files=5, max_fields=5, max_field_bytes=100)
    reader.feed(body[: len(body) // 2])
    with pytest.raises(MultipartError, match="ends without its closing boundary"):
        reader.finish()


def test_filename_star_wins_over_its_ascii_stand_in_and_one_that_does_not_decode_names_nothing() -> None:
    content_type = "multipart/form-data; boundary=b"

    def named(disposition: bytes) -> str | None:
        body = b"--b\r\nContent-Disposition: form-data; name=\"audio\"; " + disposition + b"\r\n\r\nRIFF\r\n--b--\r\n"
        return ours(body, content_type)[0][1]

    assert named(b"filename=\"_ take 2.wav\"; filename*=UTF-8''%F0%9F%8E%A4%20take%202.wav") == "🎤 take 2.wav"
    assert named(b"filename*=UTF-8''%F0%9F%8E%A4.wav; filename=\"_.wav\"") == "🎤.wav"  # in either order
    assert named(b"filename=\"plain.wav\"; filename*=UTF-8''%FF.wav") == "plain.wav"
    assert named(b"filename*=UTF-8''%FF.wav") == ""  # a file part, with no usable name
