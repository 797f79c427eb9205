"""Pure ASGI middleware: request context (id, access log, metrics, last-resort 500), the body limit, admission,
HEAD, byte ranges and CORS problems.

Pure ASGI rather than BaseHTTPMiddleware so streamed responses pass through frame by frame and the
latency histogram measures until the last byte has left.
"""

from __future__ import annotations

import asyncio
import logging
import re
import time
import uuid

from starlette.datastructures import Headers, MutableHeaders
from starlette.middleware.cors import CORSMiddleware
from starlette.responses import JSONResponse, Response
from starlette.requests import ClientDisconnect
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from app.api.logs import request_id_var, trace_id_var
from app.api.metrics import Metrics
from app.api.problems import HTTP_TITLES, BodyStalled, BodyTooLarge, problem_body
from app.errors import OverLimit, ServiceBusy, shortened, storage_full
from app.pool import InferencePool

log = logging.getLogger("app.access")
_SANE_ID = re.compile(r"^[A-Za-z0-9._:\-]{1,128}$")
_TRACEPARENT = re.compile(r"^[0-9a-f]{2}-([0-9a-f]{32})-([0-9a-f]{16})-[0-9a-f]{2}$")  # W3C Trace Context
METHODS = frozenset({"GET", "HEAD", "POST", "PUT", "PATCH", "DELETE", "OPTIONS"})
# Pages FastAPI serves itself (no route template in the scope); any other unrouted path is "unmatched".
_FIXED_PATHS = frozenset({"/docs", "/docs/oauth2-redirect", "/redoc", "/openapi.json"})


def route_label(scope: Scope) -> str:
    """The route template ("/v1/models/{name}") so label cardinality stays bounded."""
    route = scope.get("route")
    path = getattr(route, "path", None)
    if isinstance(path, str):
        return path
    return scope.get("path", "") if scope.get("path", "") in _FIXED_PATHS else "unmatched"


def method_label(scope: Scope) -> str:
    """A made-up method ("FOO") is "other": every label value comes from a fixed set."""
    method = scope.get("method", "")
    return method if method in METHODS else "other"


class RequestContextMiddleware:
    """X-Request-ID on every response, a JSON access log line, request metrics, 500 as problem+json."""

    def __init__(self, app: ASGIApp, metrics: Metrics) -> None:
        self.app = app
        self.metrics = metrics

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        headers = Headers(scope=scope)
        incoming = headers.get("x-request-id", "")
        request_id = incoming if _SANE_ID.match(incoming) else uuid.uuid4().hex
        scope.setdefault("state", {})["request_id"] = request_id
        token = request_id_var.set(request_id)
        trace = _TRACEPARENT.match(headers.get("traceparent", "").strip().lower())
        trace_token = trace_id_var.set(trace.group(1) if trace else None)
        start = time.perf_counter()
        status = 500
        started = False

        async def send_wrapper(message: Message) -> None:
            nonlocal status, started
            if message["type"] == "http.response.start":
                started = True
                status = message["status"]
                MutableHeaders(scope=message)["X-Request-ID"] = request_id
            await send(message)

        self.metrics.in_flight_requests.inc()
        try:
            await self.app(scope, receive, send_wrapper)
        except ClientDisconnect:  # the client hung up during its upload: its doing, not ours (nginx's 499)
            status = 499
        except Exception as exc:
            full = storage_full(exc)
            if full is not None and not started:  # the disk, not a bug: a 503 to retry and one log line
                log.warning("storage full", extra={"path": scope.get("path"), "error": str(exc)[:200]})
                await send_problem(send, full.status, full.code, full.title, full.detail, request_id,
                                    instance=scope.get("path"),
                                    headers=[(b"retry-after", str(full.extra["retry_after"]).encode())])
                status = full.status
                return
            log.exception("unhandled error", extra={"path": scope.get("path")})
            if not started:
                await send_problem(send, 500, "internal-error", "Internal error",
                                    "The server failed on this request; report the request id.", request_id,
                                    instance=scope.get("path"))
                status = 500
            else:
                raise
        finally:
            elapsed = time.perf_counter() - start
            route = route_label(scope)
            method = method_label(scope)
            self.metrics.in_flight_requests.dec()
            self.metrics.requests.labels(method, route, str(status)).inc()
            self.metrics.latency.labels(method, route).observe(elapsed)
            log.info("request", extra={"method": scope.get("method", "")[:16], "route": route,
                                       "path": scope.get("path", "")[:256], "status": status,
                                       "duration_ms": round(elapsed * 1000, 2)})
            trace_id_var.reset(trace_token)
            request_id_var.reset(token)


def _copy_routing(inner: Scope, scope: Scope) -> None:
    """What routing found in a middleware's copy of the scope, back into the server's own: the access log and
    the metrics' route label read it there."""
    for key in ("route", "endpoint", "path_params"):
        if key in inner:
            scope[key] = inner[key]


class HeadAsGetMiddleware:
    """HEAD answered as GET without the body (RFC 9110 §9.3.2): the routes declare GET only."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http" or scope["method"] != "HEAD":
            await self.app(scope, receive, send)
            return

        async def without_body(message: Message) -> None:
            await send({**message, "body": b""} if message["type"] == "http.response.body" else message)

        # A copy, not the server's own scope, which must go on saying HEAD (it then expects no body); what
        # routing found is copied back for the access log and the metrics' route label. A route whose body is
        # costly to make (results.zip) reads request.state.head and skips it.
        inner = {**scope, "method": "GET", "state": {**scope.get("state", {}), "head": True}}
        try:
            await self.app(inner, receive, without_body)
        finally:
            _copy_routing(inner, scope)


_BYTE_RANGE = re.compile(r"\s*(?:(\d{1,18})-(\d{0,18})|-\d{1,18})\s*")


def _parses_as_range(value: str) -> bool:
    """``bytes=first-last, first-, -suffix`` with first <= last: RFC 9110 §14.1.2."""
    unit, _, ranges = value.partition("=")
    if unit.strip().lower() != "bytes" or not ranges.strip():
        return False
    for spec in ranges.split(","):
        match = _BYTE_RANGE.fullmatch(spec)
        if match is None or (match.group(2) and int(match.group(1)) > int(match.group(2))):
            return False
    return True


class RangeMiddleware:
    """Range requests as RFC 9110 §14.2 has them, for every file the service sends (results, viewer, examples).

    A Range that does not parse is ignored: the whole file, 200. One past the end of the file is a 416 in
    problem+json, with the Content-Range that says the file's length.
    """

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        ranges = [v for k, v in scope.get("headers", ()) if k == b"range"] if scope["type"] == "http" else []
        if not ranges:
            await self.app(scope, receive, send)
            return
        value = ranges[0]
        if len(ranges) > 1 or not _parses_as_range(value.decode("latin-1")):  # two Range headers are invalid too
            inner = {**scope, "headers": [(k, v) for k, v in scope["headers"] if k != b"range"]}
            try:
                await self.app(inner, receive, send)
            finally:
                _copy_routing(inner, scope)
            return
        unsatisfiable = False

        async def as_problem(message: Message) -> None:
            nonlocal unsatisfiable
            if message["type"] == "http.response.start" and message["status"] == 416:
                unsatisfiable = True
                length = [(k, v) for k, v in message.get("headers", []) if k.lower() == b"content-range"]
                code, title = HTTP_TITLES[416]
                await send_problem(send, 416, code, title,
                                    f"The Range {value.decode('latin-1')[:60]!r} starts past the end of the file; "
                                    "ask for bytes within its length (Content-Range) or drop the Range header.",
                                    request_id_var.get(), instance=scope.get("path"), headers=length)
            elif not unsatisfiable:
                await send(message)

        await self.app(scope, receive, as_problem)


class BodyLimitMiddleware:
    """413 while the body streams in: by Content-Length at once, else by counting bytes as they arrive.

    Runs before any multipart parsing, so an oversized upload is never spooled to disk.
    """

    def __init__(self, app: ASGIApp, max_bytes: int, per_path: dict[str, tuple[int, str]] | None = None,
                 stall_seconds: float = 30.0, min_rate: float = 0.0) -> None:
        self.app = app
        self.max_bytes = max_bytes
        self.per_path = per_path or {}  # path → (limit, setting that raises it), e.g. the jobs endpoint
        self.stall_seconds = stall_seconds  # a body that sends nothing for this long is dropped (408)
        # A byte now and then resets the stall timer, so a trickle could hold an inference place for hours:
        # each stall window of waiting must also bring this many bytes a second. Window by window, not on
        # average, or a body sent fast at first could then trickle for as long as its head start lasts.
        self.min_rate = min_rate

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        headers = Headers(scope=scope)
        length = headers.get("content-length")
        request_id = scope.get("state", {}).get("request_id")
        coding = headers.get("content-encoding", "identity").strip().lower()
        if coding not in ("", "identity"):  # RFC 9110 §8.4.1: a coding the server does not take is a 415
            await send_problem(send, 415, *HTTP_TITLES[415],
                                f"The request body is sent with Content-Encoding {shortened(coding)!r}, which the service "
                                "does not decode; send it uncompressed.",
                                request_id, close=True, instance=scope.get("path"),
                                headers=[(b"accept-encoding", b"identity")])  # RFC 9110 §15.5.16
            return
        max_bytes, setting = self.per_path.get(scope.get("path", ""), (self.max_bytes, "GESTURE_MAX_UPLOAD_BYTES"))
        if length is not None and length.isdigit() and int(length) > max_bytes:
            await send_problem(send, 413, OverLimit.code, OverLimit.title, BodyTooLarge(max_bytes, setting)
                                .detail, request_id, limit=max_bytes, close=True, instance=scope.get("path"))
            return
        received = 0
        started = False
        body_done = scope.get("method") in ("GET", "HEAD", "OPTIONS", "DELETE") and length in (None, "0")
        waited = 0.0  # seconds spent waiting for the client's bytes (not for the app, which may read late)
        window_waited, window_received = 0.0, 0  # where the current rate window began

        async def counting_receive() -> Message:
            nonlocal received, body_done, waited, window_waited, window_received
            if body_done:  # after the body only a disconnect can come: wait as long as it takes
                return await receive()
            asked = time.perf_counter()
            try:
                message = await asyncio.wait_for(receive(), self.stall_seconds)
            except TimeoutError:
                raise BodyStalled(self.stall_seconds) from None
            finally:
                waited += time.perf_counter() - asked
            if message["type"] == "http.request":
                received += len(message.get("body", b""))
                body_done = not message.get("more_body", False)
                if received > max_bytes:
                    raise BodyTooLarge(max_bytes, setting)
                span = waited - window_waited
                if not body_done and span > self.stall_seconds:
                    if received - window_received < self.min_rate * span:
                        raise BodyStalled(self.stall_seconds, (
                            f"The request body arrived at {(received - window_received) / span:.0f} bytes a second "
                            f"over the last {span:.0f} s, under the {self.min_rate:g} the service waits for "
                            "(GESTURE_MIN_UPLOAD_BYTES_PER_SECOND); send it again over a faster connection."))
                    window_waited, window_received = waited, received
            return message

        async def send_wrapper(message: Message) -> None:
            nonlocal started
            started = started or message["type"] == "http.response.start"
            await send(message)

        try:
            await self.app(scope, counting_receive, send_wrapper)
        except BodyTooLarge as exc:  # only when no handler turned it into a response first
            if started:
                raise
            await send_problem(send, 413, OverLimit.code, OverLimit.title, exc.detail, request_id,
                                limit=max_bytes, close=True, instance=scope.get("path"))
        except BodyStalled as exc:
            if started:
                raise
            await send_problem(send, 408, "request-timeout", "The request body stalled", exc.detail, request_id,
                                close=True, instance=scope.get("path"))


class AdmissionMiddleware:
    """POST /v1/gestures (and /v1/transcripts, whose parsing is CPU work on a body of up to 2 MB) takes its
    place in the inference pool here, at the edge: a full service answers 503 at once, before routing,
    dependency solving or reading the body, which keeps the event loop free for the requests it can serve
    and bounds the bodies held. The place travels to the route in ``scope["state"]["ticket"]``."""

    def __init__(self, app: ASGIApp, pool: InferencePool,
                 paths: tuple[str, ...] = ("/v1/gestures", "/v1/transcripts")) -> None:
        self.app = app
        self.pool = pool
        self.paths = paths

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http" or scope.get("method") != "POST" or scope.get("path") not in self.paths:
            await self.app(scope, receive, send)
            return
        try:
            ticket = self.pool.admit()
        except ServiceBusy as exc:
            retry = [(b"retry-after", str(exc.extra.get("retry_after", 1)).encode())]
            await send_problem(send, 503, exc.code, exc.title, exc.detail, scope.get("state", {}).get("request_id"),
                                instance=scope["path"], headers=retry)
            return
        scope.setdefault("state", {})["ticket"] = ticket
        try:
            await self.app(scope, receive, send)
        finally:
            ticket.release()  # a no-op once a job has run on it


async def send_problem(send: Send, status: int, code: str, title: str, detail: str, request_id: str | None,
                        close: bool = False, instance: str | None = None,
                        headers: list[tuple[bytes, bytes]] | None = None, **extra: object) -> None:
    import json

    body = json.dumps(problem_body(status, code, title, detail, request_id, instance=instance, **extra)).encode()
    headers = [(b"content-type", b"application/problem+json"), (b"content-length", str(len(body)).encode()),
               *(headers or [])]
    if request_id:
        headers.append((b"x-request-id", request_id.encode()))
    if close:  # the rest of the body will not be read: the connection cannot be reused
        headers.append((b"connection", b"close"))
    await send({"type": "http.response.start", "status": status, "headers": headers})
    await send({"type": "http.response.body", "body": body})


class ProblemCORSMiddleware(CORSMiddleware):
    """Starlette's CORS, with a refused preflight as problem+json that says what is not allowed."""

    def preflight_response(self, request_headers: Headers) -> Response:
        response = super().preflight_response(request_headers)
        if response.status_code != 400:
            return response
        refused = bytes(response.body).decode().removeprefix("Disallowed CORS ")
        detail = (f"The cross-origin request is not allowed ({refused}); the service allows the origins in "
                  "GESTURE_CORS_ORIGINS, the methods GET, POST, DELETE, OPTIONS and the headers it documents.")
        headers = {k: v for k, v in response.headers.items() if k.lower().startswith("access-control-")}
        body = problem_body(400, "cors-refused", "Cross-origin request refused", detail, None)
        return JSONResponse(body, status_code=400, headers=headers, media_type="application/problem+json")
