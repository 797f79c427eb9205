"""uvicorn's httptools protocol with a deadline and a size limit for the request head.

httptools (llhttp, in C) rather than h11 (pure Python) because the event loop parses every request:
under load, h11's parsing stood in front of health checks (liveness p90 55 → 40 ms, p99 in proportion).
uvicorn times out idle keep-alive connections but not one that opens and never finishes its request
line and headers (slowloris): it would stay open for ever. This protocol closes a connection whose head
is not complete ``header_timeout`` seconds after it opened or after its last response. Nor does it bound the
head's size (the parser buffers a 30-MB header whole): a head over MAX_HEAD_BYTES gets 431 and the
connection is closed.
"""

from __future__ import annotations

import asyncio
import json
import uuid

from uvicorn.protocols.http.httptools_impl import HttpToolsProtocol

from app.api.problems import problem_body

_BAD_HTTP = ("The request is not valid HTTP/1.1 ({why}). Send a request line 'METHOD /path HTTP/1.1' with one of "
             "GET, HEAD, POST, PUT, PATCH, DELETE, OPTIONS, then well-formed headers and a body that matches them.")


MAX_HEAD_BYTES = 64 * 1024  # request line and headers; browsers and proxies stay far below it


class TimedHttpToolsProtocol(HttpToolsProtocol):
    header_timeout: float = 10.0
    _head_timer: asyncio.TimerHandle | None = None
    # Bytes received while a request head is incomplete: from the connection's start or the parser's message
    # begin to the end of the headers; None in between (a body, or the rest of one the app did not read).
    _head_bytes: int | None = 0
    _parsed_head = 0  # bytes of the request line and headers the parser has handed over for this request
    _refused = False  # a problem was written and the connection is closing: the parser's callbacks are ignored

    def connection_made(self, transport: asyncio.Transport) -> None:  # type: ignore[override]
        super().connection_made(transport)
        self._arm()

    def data_received(self, data: bytes) -> None:
        if self._head_bytes is not None:
            self._head_bytes += len(data)
        super().data_received(data)
        if self._head_bytes is not None and self._head_bytes > MAX_HEAD_BYTES and not self._refused:
            self._refuse_head()  # a head still arriving: never let the parser buffer it whole

    def on_message_begin(self) -> None:
        super().on_message_begin()
        self._head_bytes = 0
        self._parsed_head = 0

    def on_url(self, url: bytes) -> None:
        self._count_head(len(url))
        super().on_url(url)

    def on_header(self, name: bytes, value: bytes) -> None:
        # A head that arrives in one packet is parsed whole before data_received can count it: count here.
        self._count_head(len(name) + len(value) + 4)
        if not self._refused:
            super().on_header(name, value)

    def handle_websocket_upgrade(self) -> None:
        if not self._refused:  # a head refused with 431 is not upgraded either
            super().handle_websocket_upgrade()

    def on_headers_complete(self) -> None:
        self._disarm()
        self._head_bytes = None
        if not self._refused:
            super().on_headers_complete()

    def on_body(self, body: bytes) -> None:
        if not self._refused:
            super().on_body(body)

    def on_message_complete(self) -> None:
        if not self._refused:
            super().on_message_complete()

    def _count_head(self, size: int) -> None:
        if self._head_bytes is None:
            return  # chunked trailers come after the head: the body's limits cover them
        self._parsed_head += size
        if self._parsed_head > MAX_HEAD_BYTES and not self._refused:
            self._refuse_head()

    def _refuse_head(self) -> None:
        if self._request_in_flight():  # a pipelined head behind a response being sent: no answer can go between
            self._refused = True
            self.transport.close()
            return
        self._refuse(431, "Request Header Fields Too Large", "headers-too-large", "The request head is too large",
                     f"The request line and headers are over {MAX_HEAD_BYTES} bytes; send fewer or shorter headers.")

    def on_response_complete(self) -> None:
        super().on_response_complete()
        if not self._request_in_flight():  # a pipelined request already has its head
            self._arm()  # the next request's head has the same deadline

    def connection_lost(self, exc: Exception | None) -> None:
        self._disarm()
        super().connection_lost(exc)

    def send_400_response(self, msg: str) -> None:
        """A request the parser refuses (a made-up method, a broken header) gets problem+json like any other."""
        if self._refused:
            return
        self._refuse(400, "Bad Request", "bad-http", "Malformed HTTP request", _BAD_HTTP.format(why=msg))

    def _refuse(self, status: int, reason: str, code: str, title: str, detail: str) -> None:
        """A problem+json response written before any request exists, then the connection closed."""
        self._refused = True
        request_id = uuid.uuid4().hex
        body = json.dumps(problem_body(status, code, title, detail, request_id)).encode()
        head = [f"HTTP/1.1 {status} {reason}".encode(), b"content-type: application/problem+json",
                b"content-length: " + str(len(body)).encode(), b"x-request-id: " + request_id.encode(),
                b"connection: close"]
        self.logger.info("request refused: %s", detail, extra={"request_id": request_id})
        self.transport.write(b"\r\n".join(head) + b"\r\n\r\n" + body)
        self.transport.close()

    def _request_in_flight(self) -> bool:
        return self.cycle is not None and not self.cycle.response_complete

    def _arm(self) -> None:
        self._disarm()
        if not self.transport.is_closing():
            self._head_timer = self.loop.call_later(self.header_timeout, self._head_too_slow)

    def _disarm(self) -> None:
        if self._head_timer is not None:
            self._head_timer.cancel()
            self._head_timer = None

    def _head_too_slow(self) -> None:
        self._head_timer = None
        if not self._request_in_flight() and not self.transport.is_closing():
            self.logger.info("request head not complete in %.0f s; connection closed", self.header_timeout)
            self.transport.close()


def timed_http(header_timeout: float) -> type[TimedHttpToolsProtocol]:
    """The protocol class for uvicorn's ``http=`` with this deadline."""
    return type("TimedHttpToolsProtocol", (TimedHttpToolsProtocol,), {"header_timeout": header_timeout})
