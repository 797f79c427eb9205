"""RFC 9457 problem documents: the one place where errors become HTTP responses.

Every 4xx and 5xx the service sends is ``application/problem+json`` with ``type``, ``title``, ``status``,
``detail`` (what to change), a machine-readable ``code`` and the ``request_id``; library errors
(app.errors.GestureError), request-validation errors and Starlette's own HTTP errors (404, 405, 413)
all pass through :func:`problem_response`.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Iterator
from typing import Any

from fastapi import FastAPI, Request, WebSocket
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException as StarletteHTTPException

from app.errors import GestureError, NotAcceptable, OverLimit, ServiceBusy, Unauthorized, shortened

PROBLEM_MEDIA_TYPE = "application/problem+json"
# Problem types are tag URIs (RFC 4151): stable identifiers that are not meant to be dereferenced.
TYPE_PREFIX = "tag:speech-gesture-gan,2024:problem:"
log = logging.getLogger("app.api")

HTTP_TITLES = {
    400: ("bad-request", "The request could not be read"),
    401: (Unauthorized.code, Unauthorized.title),
    404: ("not-found", "No such resource"),
    405: ("method-not-allowed", "Method not allowed"),
    406: (NotAcceptable.code, NotAcceptable.title),
    408: ("request-timeout", "The request body stalled"),
    413: (OverLimit.code, OverLimit.title),
    415: ("unsupported-media-type", "Unsupported media type"),
    416: ("range-not-satisfiable", "Range not satisfiable"),
    422: ("invalid-request", "The request is not valid"),
    426: ("upgrade-required", "Upgrade required"),
    500: ("internal-error", "Internal error"),
    501: ("not-implemented", "Not implemented"),
    505: ("http-version-not-supported", "HTTP version not supported"),
}


class BodyTooLarge(StarletteHTTPException):
    """Raised by the body-limit middleware while the upload streams in."""

    def __init__(self, limit: int, setting: str = "GESTURE_MAX_UPLOAD_BYTES") -> None:
        super().__init__(
            413,
            f"The request body is over the limit of {limit} bytes; send shorter audio or raise {setting}.",
        )
        self.limit = limit


class BodyStalled(StarletteHTTPException):
    """Raised by the body-limit middleware when an upload sends nothing for too long."""

    def __init__(self, seconds: float, detail: str | None = None) -> None:
        super().__init__(408, detail or f"The request body sent nothing for {seconds:g} s and was dropped; send it "
                                        "again without pausing (GESTURE_BODY_TIMEOUT_SECONDS).")


class ProblemResponse(JSONResponse):
    media_type = PROBLEM_MEDIA_TYPE

    def render(self, content: Any) -> bytes:
        # A detail may quote what a client sent; a lone UTF-16 surrogate in it must not turn a 4xx into a 500.
        return json.dumps(content, ensure_ascii=False, allow_nan=False, separators=(",", ":")).encode("utf-8", "replace")


def problem_body(status: int, code: str, title: str, detail: str, request_id: str | None,
                 instance: str | None = None, **extra: Any) -> dict:
    body: dict[str, Any] = {"type": TYPE_PREFIX + code, "title": title, "status": status, "detail": detail,
                            "code": code}
    if instance:  # the path that failed, relative (never built from the Host header); a 60-KB id need not return
        body["instance"] = shortened(instance, 256)
    if request_id:
        body["request_id"] = request_id
    body.update({k: v for k, v in extra.items() if k not in body})
    return body


def problem_response(
    request: Request | None,
    status: int,
    code: str,
    title: str,
    detail: str,
    headers: dict[str, str] | None = None,
    **extra: Any,
) -> ProblemResponse:
    request_id = getattr(request.state, "request_id", None) if request is not None else None
    instance = request.url.path if request is not None else None
    if instance is not None and (instance == "/v2" or instance.startswith("/v2/")):
        # The Open Inference Protocol's error body is {"error": message}; problem+json may carry members of its own.
        extra.setdefault("error", detail)
    return ProblemResponse(problem_body(status, code, title, detail, request_id, instance, **extra), status,
                           headers=headers)


def gesture_error_response(request: Request | None, exc: GestureError) -> ProblemResponse:
    """A library error as a problem; 503 gets Retry-After, 401 gets WWW-Authenticate.

    A 503 raised with ``retry_after=None`` has no Retry-After: retrying will not help until someone fixes
    the deployment (a bundle that failed its checks), so clients are not told to come back in a second.
    """
    headers: dict[str, str] = {}
    extra = dict(exc.extra)
    if exc.status == 503:
        if extra.get("retry_after", 1) is None:
            del extra["retry_after"]
        else:
            headers["Retry-After"] = str(extra.get("retry_after", 1))
    if exc.status == 401:
        headers["WWW-Authenticate"] = str(extra.pop("challenge", 'Bearer realm="gestures"'))
    if exc.status >= 500 and not isinstance(exc, ServiceBusy):  # busy is load, counted in metrics, not a fault
        log.warning("server-side error", extra={"code": exc.code, "detail": exc.detail})
    return problem_response(request, exc.status, exc.code, exc.title, exc.detail, headers or None, **extra)


async def _gesture_error(request: Request, exc: Exception) -> ProblemResponse:
    assert isinstance(exc, GestureError)
    return gesture_error_response(request, exc)


async def _validation_error(request: Request, exc: Exception) -> ProblemResponse:
    assert isinstance(exc, RequestValidationError)
    errors: list[dict[str, Any]] = []
    for e in exc.errors():
        error = {"loc": list(e.get("loc", ())), "msg": e.get("msg", ""), "type": e.get("type", "")}
        if error not in errors:  # a query model shared by two dependencies is validated, and refused, twice
            errors.append(error)
    where = "; ".join(f"{'.'.join(map(str, e['loc']))}: {e['msg'].rstrip('.')}" for e in errors)
    return problem_response(request, 422, "invalid-request", "The request is not valid",
                            f"Fix these request fields: {where}.", errors=errors)


async def _http_error(request: Request, exc: Exception) -> ProblemResponse:
    assert isinstance(exc, StarletteHTTPException)
    code, title = HTTP_TITLES.get(exc.status_code, ("http-error", "HTTP error"))
    detail = str(exc.detail)
    if exc.status_code == 404 and detail == "Not Found":
        path = request.url.path
        bare = path.rstrip("/")
        hint = f" (without the trailing slash: {bare})" if bare and bare != path and _allowed_methods(request, bare) else ""
        detail = f"There is no resource at {path[:200]}{hint}; see /docs for the API."
    elif exc.status_code == 405:
        allowed = _allowed_methods(request)
        detail = f"{request.method[:16]} is not allowed on {request.url.path[:200]}; use {', '.join(allowed)}."
        exc.headers = {**(exc.headers or {}), "Allow": ", ".join(allowed)}
    extra = {"limit": exc.limit} if isinstance(exc, BodyTooLarge) else {}
    return problem_response(request, exc.status_code, code, title, detail, dict(exc.headers or {}) or None, **extra)


def _allowed_methods(request: Request, path: str | None = None) -> list[str]:
    """Every method some route serves at this path (Starlette's Allow names only the first route found)."""

    def routes(items: list[Any]) -> Iterator[Any]:
        for route in items:
            inner = getattr(route, "original_router", None)
            yield from routes(inner.routes) if inner is not None else [route]

    methods: set[str] = set()
    for route in routes(request.app.router.routes):
        regex = getattr(route, "path_regex", None)
        if regex is not None and regex.match(path or request.url.path):
            methods |= set(getattr(route, "methods", None) or ())
    if "GET" in methods:
        methods.add("HEAD")  # HeadAsGetMiddleware answers HEAD wherever GET is served
    return sorted(methods)


async def websocket_not_found(websocket: WebSocket) -> None:
    """A WebSocket opened at a path that has none: 404 with a problem (as uvicorn can send before the handshake),
    not Starlette's bare 403, which reads as a refused key."""
    path = websocket.url.path
    response = problem_response(websocket, 404, "not-found", "Not found",  # type: ignore[arg-type]
                                f"There is no WebSocket at {path[:200]}; live input is at /v1/live.")
    if "websocket.http.response" in websocket.scope.get("extensions", {}):
        await websocket.send_denial_response(response)
    else:
        await websocket.close(code=1008, reason="no WebSocket at this path; live input is at /v1/live")


def install(app: FastAPI) -> None:
    """Register the handlers; unexpected exceptions are caught by the request middleware (500 problem)."""
    app.add_exception_handler(GestureError, _gesture_error)
    app.add_exception_handler(RequestValidationError, _validation_error)
    app.add_exception_handler(StarletteHTTPException, _http_error)
