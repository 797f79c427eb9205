"""multipart/form-data of POST /v1/gestures, parsed in memory off the event loop.

Starlette's form parser runs on the event loop and spools file parts over 1 MB to a temporary file,
one thread hop per chunk: a 10-MB upload took 55-90 ms of the loop's time. Here the loop only collects
the (size-limited) body; python-multipart's parser then runs in a worker thread into memory, about
1 ms a MB. The rules are Starlette's: a named Content-Disposition per part, a cap on files and fields,
a size cap on text fields, the part names and file names decoded as the request's charset.
"""

from __future__ import annotations

import codecs
import re
from dataclasses import dataclass, field
from urllib.parse import unquote

from python_multipart.exceptions import FormParserError
from python_multipart.multipart import MultipartParser, MultipartState, parse_options_header

MAX_BOUNDARY = 70  # RFC 2046: 1 to 70 characters
IDENTITY_CODINGS = ("", "7bit", "8bit", "binary")  # what a Content-Transfer-Encoding may say and change nothing


def transfer_encoding_problem(name: str, coding: str) -> str | None:
    """Why a part sent with this Content-Transfer-Encoding is not read (None: it is read as it is).

    RFC 7578 §4.7 retired the header for HTTP; a base64 or quoted-printable part would otherwise be read as
    the WAV or transcript it encodes, and be refused for what it looks like instead.
    """
    coding = coding.strip().lower()
    if coding in IDENTITY_CODINGS:
        return None
    return (f"the part {name!r} is sent with Content-Transfer-Encoding: {coding[:40]}, which HTTP does not use "
            "(RFC 7578 §4.7); send the file's bytes as they are")


class MultipartError(ValueError):
    """The body is not multipart/form-data this endpoint can read; the message says why."""


class FieldTooLarge(MultipartError):
    """A text field over its limit (the caller turns it into the limit's own problem)."""


@dataclass
class Part:
    """One part: its form name, its file name (None for a text field) and its bytes."""

    name: str
    filename: str | None
    content_type: str = ""  # the part's own Content-Type header, where it has one (a charset may be in it)
    pieces: list[memoryview] = field(default_factory=list, repr=False)  # runs of the body, in order
    size: int = 0

    @property
    def data(self) -> bytes | memoryview:
        """The part's bytes: a view of the body where they are one run, as a file's nearly always are (a 46-MB
        WAV is not copied while it is parsed), else the runs joined."""
        return self.pieces[0] if len(self.pieces) == 1 else b"".join(self.pieces)


def _decode(raw: bytes, charset: str) -> str:
    try:
        return raw.decode(charset)
    except (UnicodeDecodeError, LookupError):
        return raw.decode("latin-1")


_EXTENDED_FILENAME = re.compile(rb"""filename\*\s*=\s*([^';\s]*)'[^']*'([^;\s]*)""", re.IGNORECASE)


def _extended_filename(disposition: bytes | None) -> str | None:
    """RFC 5987's filename*=UTF-8''name (RFC 7578 says forms do not use it, but some clients send only it)."""
    found = _EXTENDED_FILENAME.search(disposition or b"")
    if found is None:
        return None
    charset = _decode(found.group(1), "latin-1") or "utf-8"
    try:
        return unquote(_decode(found.group(2), "latin-1"), encoding=charset, errors="replace")
    except LookupError:
        return unquote(_decode(found.group(2), "latin-1"), encoding="latin-1")


def parse_multipart(body: bytes | bytearray, content_type: str, *, max_files: int, max_fields: int,
                    max_field_bytes: int) -> list[Part]:
    """The parts of a whole multipart body, in order. Raises MultipartError or FieldTooLarge."""
    _, params = parse_options_header(content_type)
    boundary = params.get(b"boundary")
    if not boundary:
        raise MultipartError("Missing boundary in multipart.")
    if len(boundary) > MAX_BOUNDARY:
        raise MultipartError(f"The multipart boundary is {len(boundary)} characters; RFC 2046 allows at most "
                             f"{MAX_BOUNDARY}.")
    charset = params.get(b"charset", b"utf-8").decode("latin-1")
    try:
        charset = codecs.lookup(charset).name
    except LookupError:
        charset = "latin-1"
    if b"name".decode(charset, errors="replace") != "name":  # UTF-16 and the like: the headers are ASCII-based
        charset = "utf-8"
    parts: list[Part] = []
    header_name, header_value = bytearray(), bytearray()
    disposition: bytes | None = None
    part_type = coding = ""
    counts = {"files": 0, "fields": 0}

    def on_part_begin() -> None:
        nonlocal disposition, part_type, coding
        disposition, part_type, coding = None, "", ""

    def on_header_field(data: bytes, start: int, end: int) -> None:
        header_name.extend(data[start:end])

    def on_header_value(data: bytes, start: int, end: int) -> None:
        header_value.extend(data[start:end])

    def on_header_end() -> None:
        nonlocal disposition, part_type, coding
        name = bytes(header_name).lower()
        if name == b"content-disposition":
            disposition = bytes(header_value)
        elif name == b"content-type":
            part_type = _decode(bytes(header_value), "latin-1")
        elif name == b"content-transfer-encoding":
            coding = _decode(bytes(header_value), "latin-1")
        header_name.clear()
        header_value.clear()

    def on_headers_finished() -> None:
        _, options = parse_options_header(disposition or b"")
        if b"name" not in options:
            raise MultipartError('The Content-Disposition header field "name" must be provided.')
        if (problem := transfer_encoding_problem(_decode(options[b"name"], charset), coding)) is not None:
            raise MultipartError(problem)
        filename = _decode(options[b"filename"], charset) if b"filename" in options else _extended_filename(disposition)
        kind, limit = ("files", max_files) if filename is not None else ("fields", max_fields)
        counts[kind] += 1
        if counts[kind] > limit:
            raise MultipartError(f"Too many {kind}. Maximum number of {kind} is {limit}.")
        parts.append(Part(_decode(options[b"name"], charset), filename, part_type))

    # RFC 2046 §5.1.1: text before the first boundary (a preamble) is ignored; python-multipart refuses it.
    first = body.find(b"--" + boundary)
    fed = body if first <= 0 or body[first - 1 : first] != b"\n" else bytes(body[first:])  # copied: a rare body
    whole = memoryview(fed)

    def on_part_data(data: bytes, start: int, end: int) -> None:
        part = parts[-1]
        # the parser hands out slices of what it was given; anything else it made itself is copied
        part.pieces.append(whole[start:end] if data is fed else memoryview(bytes(data[start:end])))
        part.size += end - start
        if part.filename is None and part.size > max_field_bytes:
            raise FieldTooLarge(f"The text field {part.name!r} is over {max_field_bytes} bytes.")

    callbacks = {"on_part_begin": on_part_begin, "on_header_field": on_header_field,
                 "on_header_value": on_header_value, "on_header_end": on_header_end,
                 "on_headers_finished": on_headers_finished, "on_part_data": on_part_data}
    try:
        parser = MultipartParser(boundary, callbacks)  # type: ignore[arg-type]
        parser.write(fed)
        parser.finalize()
    except FormParserError as exc:
        raise MultipartError(f"Invalid multipart data: {str(exc)[:120]}") from exc
    if parser.state != MultipartState.END:  # the last part was never closed: the upload was cut off
        raise MultipartError(f"The multipart body ends without its closing boundary (--{_decode(boundary, 'latin-1')}--): "
                             "the upload was cut short; send it again.")
    return parts


def text_of(part: Part, content_type: str) -> str:
    """A text field's value as Starlette gives it: the request's charset, else latin-1."""
    _, params = parse_options_header(content_type)
    return _decode(bytes(part.data), params.get(b"charset", b"utf-8").decode("latin-1"))
