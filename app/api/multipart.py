"""multipart/form-data of POST /v1/gestures and POST /v1/jobs, parsed off the event loop.

Starlette's form parser runs on the event loop and spools file parts over 1 MB to a temporary file,
one thread hop per chunk: a 10-MB upload took 55-90 ms of the loop's time. Here the loop only collects
the (size-limited) body; python-multipart's parser then runs in a worker thread, about 1 ms a MB: over the
whole body into memory for /v1/gestures (the parts are views of it), a megabyte at a time into spooled files
for a job's upload of up to half a gigabyte. The rules are Starlette's: a named Content-Disposition per
part, a cap on files and fields, a size cap on text fields, the part names and file names decoded as the
request's charset; and RFC 2046's and RFC 7578's where Starlette's differ (a preamble is skipped, a file
named only by filename*= is a file, a Content-Transfer-Encoding is refused).
"""

from __future__ import annotations

import codecs
import io
import re
from dataclasses import dataclass, field
from typing import Any, BinaryIO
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
    start: int = 0  # where a file part begins in the reader's spool, where it has one
    file: BinaryIO | None = field(default=None, repr=False)  # a spooled part, as a file of its own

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
    """RFC 5987's filename*=UTF-8''name (RFC 7578 says forms do not use it, but some clients send only it, and
    others both, the plain one as an ASCII stand-in). None without one; "" when it does not decode."""
    found = _EXTENDED_FILENAME.search(disposition or b"")
    if found is None:
        return None
    charset = _decode(found.group(1), "latin-1") or "utf-8"
    try:
        return unquote(_decode(found.group(2), "latin-1"), encoding=charset, errors="strict")
    except LookupError:
        return unquote(_decode(found.group(2), "latin-1"), encoding="latin-1")
    except UnicodeDecodeError:  # "%FF" in UTF-8: no name rather than one of replacement characters
        return ""


def parse_multipart(body: bytes | bytearray, content_type: str, *, max_files: int, max_fields: int,
                    max_field_bytes: int) -> list[Part]:
    """The parts of a whole multipart body, in order, as views of it. Raises MultipartError or FieldTooLarge."""
    reader = MultipartReader(content_type, max_files=max_files, max_fields=max_fields, max_field_bytes=max_field_bytes)
    reader.feed(body, keep=True)
    return reader.finish()


PREAMBLE_LIMIT = 64 * 1024  # text before the first boundary that is skipped; more is not multipart


class MultipartReader:
    """python-multipart's parser with Starlette's rules, fed a body whole or chunk by chunk.

    A part's bytes go to views of the body where it was fed whole and kept (nothing copied), else to copies;
    file parts go to ``spool`` where one is given (a job's upload of half a gigabyte), one after the other,
    each then read as a window of it: one file however many parts, as the body is one buffer for a request.
    """

    def __init__(self, content_type: str, *, max_files: int, max_fields: int, max_field_bytes: int,
                 spool: BinaryIO | None = None) -> None:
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
        self.boundary, self.charset = boundary, charset
        self.limits = {"files": max_files, "fields": max_fields}
        self.max_field_bytes = max_field_bytes
        self.spool = spool
        self.parts: list[Part] = []
        self._counts = {"files": 0, "fields": 0}
        self._header_name, self._header_value = bytearray(), bytearray()
        self._disposition: bytes | None = None
        self._part_type = self._coding = ""
        self._head: bytearray | None = bytearray()  # until the first boundary is seen (a preamble is skipped)
        self._fed: bytes | bytearray | None = None  # what the parser is reading now, when its views are kept
        self._view = memoryview(b"")
        callbacks = {"on_part_begin": self._on_part_begin, "on_header_field": self._on_header_field,
                     "on_header_value": self._on_header_value, "on_header_end": self._on_header_end,
                     "on_headers_finished": self._on_headers_finished, "on_part_data": self._on_part_data}
        self._parser = MultipartParser(boundary, callbacks)  # type: ignore[arg-type]

    def feed(self, chunk: bytes | bytearray, keep: bool = False) -> None:
        """Parse the next bytes of the body; ``keep``: the caller keeps ``chunk`` alive and unchanged, so
        parts may be views of it."""
        if self._head is not None:  # RFC 2046 §5.1.1: text before the first boundary is ignored
            first = _first_boundary(bytes(self._head) + bytes(chunk) if self._head else chunk, self.boundary)
            if first is None:
                self._head += chunk
                if len(self._head) > PREAMBLE_LIMIT:  # not multipart: the parser says why
                    head, self._head = bytes(self._head), None
                    self._write(head, keep=False)
                return
            if self._head or first:  # a preamble (rare): copied once without it
                chunk, keep = (bytes(self._head) + bytes(chunk))[first:], False
            self._head = None
        self._write(chunk, keep)

    def finish(self) -> list[Part]:
        """The parts, files rewound; MultipartError when the body was not whole."""
        if self._head is not None:
            head, self._head = bytes(self._head), None
            self._write(head, keep=False)
        try:
            self._parser.finalize()
        except FormParserError as exc:
            raise MultipartError(f"Invalid multipart data: {str(exc)[:120]}") from exc
        if self._parser.state != MultipartState.END:  # the last part was never closed: the upload was cut off
            raise MultipartError(f"The multipart body ends without its closing boundary "
                                 f"(--{_decode(self.boundary, 'latin-1')}--): the upload was cut short; send it again.")
        if self.spool is not None:
            for part in self.parts:
                if part.filename is not None:
                    part.file = FileWindow(self.spool, part.start, part.size)
        return self.parts

    def close(self) -> None:
        """Close the spool the file parts were written to."""
        if self.spool is not None:
            self.spool.close()

    def _write(self, chunk: bytes | bytearray, keep: bool) -> None:
        self._fed, self._view = (chunk, memoryview(chunk)) if keep else (None, memoryview(b""))
        try:
            self._parser.write(chunk)
        except FormParserError as exc:
            why = str(exc)[:120]
            if "CR" in why or "LF" in why:  # "Did not find CR at end of boundary": a body written with LF alone
                why += "; multipart lines end with CRLF (\\r\\n), not LF alone"
            elif why.startswith("Maximum header size"):
                why += f"; a part's header line may be {self._parser.max_header_size} bytes at most"
            elif why.startswith("Maximum header count"):
                why += f"; a part may have {self._parser.max_header_count} header lines at most"
            raise MultipartError(f"Invalid multipart data: {why}") from exc
        finally:
            self._fed, self._view = None, memoryview(b"")

    def _on_part_begin(self) -> None:
        self._disposition, self._part_type, self._coding = None, "", ""

    def _on_header_field(self, data: bytes, start: int, end: int) -> None:
        self._header_name.extend(data[start:end])

    def _on_header_value(self, data: bytes, start: int, end: int) -> None:
        self._header_value.extend(data[start:end])

    def _on_header_end(self) -> None:
        name, value = bytes(self._header_name).lower(), bytes(self._header_value)
        if name == b"content-disposition":
            self._disposition = value
        elif name == b"content-type":
            self._part_type = _decode(value, "latin-1")
        elif name == b"content-transfer-encoding":
            self._coding = _decode(value, "latin-1")
        self._header_name.clear()
        self._header_value.clear()

    def _on_headers_finished(self) -> None:
        _, options = parse_options_header(self._disposition or b"")
        if b"name" not in options:
            raise MultipartError('The Content-Disposition header field "name" must be provided.')
        name = _decode(options[b"name"], self.charset)
        if (problem := transfer_encoding_problem(name, self._coding)) is not None:
            raise MultipartError(problem)
        plain = _decode(options[b"filename"], self.charset) if b"filename" in options else None
        extended = _extended_filename(self._disposition)  # RFC 6266 §4.3: it wins over the plain stand-in
        filename = extended if extended else plain if plain is not None else extended
        kind = "files" if filename is not None else "fields"
        self._counts[kind] += 1
        if self._counts[kind] > self.limits[kind]:
            raise MultipartError(f"Too many {kind}. Maximum number of {kind} is {self.limits[kind]}.")
        start = self.spool.tell() if filename is not None and self.spool is not None else 0
        self.parts.append(Part(name, filename, self._part_type, start=start))

    def _on_part_data(self, data: bytes, start: int, end: int) -> None:
        part = self.parts[-1]
        if part.filename is not None and self.spool is not None:
            self.spool.write(data[start:end])
        else:  # the parser hands out slices of what it was given; anything else it made itself is copied
            part.pieces.append(self._view[start:end] if data is self._fed else memoryview(bytes(data[start:end])))
        part.size += end - start
        if part.filename is None and part.size > self.max_field_bytes:
            raise FieldTooLarge(f"The text field {part.name!r} is over {self.max_field_bytes} bytes.")


class FileWindow(io.RawIOBase):
    """Bytes ``start`` .. ``start + size`` of a file, as a file of its own (read and seek; closing it leaves the
    file open, for the other parts in it)."""

    def __init__(self, file: BinaryIO, start: int, size: int) -> None:
        super().__init__()
        self._file, self._start, self._size, self._at = file, start, size, 0

    def readable(self) -> bool:
        return True

    def seekable(self) -> bool:
        return True

    def seek(self, offset: int, whence: int = io.SEEK_SET) -> int:
        base = {io.SEEK_SET: 0, io.SEEK_CUR: self._at, io.SEEK_END: self._size}[whence]
        self._at = max(0, base + offset)
        return self._at

    def tell(self) -> int:
        return self._at

    def readinto(self, buffer: Any) -> int:
        wanted = max(0, min(len(buffer), self._size - self._at))
        self._file.seek(self._start + self._at)
        data = self._file.read(wanted)
        buffer[: len(data)] = data
        self._at += len(data)
        return len(data)


def _first_boundary(data: bytes | bytearray, boundary: bytes) -> int | None:
    """Where the first boundary line starts: at the beginning or after a line break (None: not seen yet)."""
    at = data.find(b"--" + boundary)
    while at > 0 and data[at - 1 : at] != b"\n":
        at = data.find(b"--" + boundary, at + 1)
    return None if at < 0 else at


def text_of(part: Part, content_type: str) -> str:
    """A text field's value as Starlette gives it: the request's charset, else latin-1."""
    _, params = parse_options_header(content_type)
    return _decode(bytes(part.data), params.get(b"charset", b"utf-8").decode("latin-1"))
