"""The request head as RFC 9112 has it, before anything reads the body: one Host, which the service answers
to, and a body framed by chunked alone.

uvicorn's parser lets through what RFC 9112 says a server must refuse: an HTTP/1.1 request without a Host or
with two (§3.2; a proxy that routes on the other one would disagree with us about where the request goes),
a Transfer-Encoding other than chunked (§6.1), whose coding was then silently left on the body, or one on an
HTTP/1.0 request, and a request line of another version ("HTTP/2.0" was served as 1.1).
"""

from __future__ import annotations

import re

from starlette.datastructures import Headers
from starlette.types import ASGIApp, Receive, Scope, Send

from app.api.middleware import send_problem
from app.api.problems import HTTP_TITLES
from app.errors import shortened


# RFC 3986's host (an IP literal, or a name of unreserved, percent-encoded and sub-delimiter characters) and port.
_HOST = re.compile(r"(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9\-._~%!$&'()*+,;=]*)(:[0-9]*)?")


class RequestHeadMiddleware:
    """505 for a version other than 1.0 and 1.1; 400 for Transfer-Encoding on HTTP/1.0, for an HTTP/1.1 request
    without exactly one Host, for a Host that is no host name, and for a body sent with an Upgrade uvicorn cannot
    follow; 501 for a body coding other than chunked."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] not in ("http", "websocket"):
            await self.app(scope, receive, send)
            return
        hosts = [v for k, v in scope["headers"] if k == b"host"]
        codings = [c.strip().lower() for k, v in scope["headers"] if k == b"transfer-encoding"
                   for c in v.decode("latin-1").split(",") if c.strip()]
        status, detail = 0, ""
        version = scope.get("http_version", "1.1")
        if version not in ("1.0", "1.1"):  # uvicorn reads an "HTTP/2.0" request line as if it were 1.1
            status, detail = 505, (f"The request line says HTTP/{shortened(version, 10)}; this service speaks HTTP/1.1 "
                                   "(and 1.0). Send HTTP/1.1, or put an HTTP/2 proxy in front of it.")
        elif version == "1.0" and codings:  # RFC 9112 §6.1: the framing of such a message is faulty
            status, detail = 400, "An HTTP/1.0 request cannot use Transfer-Encoding (RFC 9112 §6.1); send Content-Length."
        elif len(hosts) > 1:
            status, detail = 400, f"The request has {len(hosts)} Host headers; send exactly one (RFC 9112 §3.2)."
        elif not hosts and version == "1.1":
            status, detail = 400, "An HTTP/1.1 request needs a Host header (RFC 9112 §3.2); send the service's name."
        elif hosts and not _HOST.fullmatch(hosts[0].decode("latin-1")):
            status, detail = 400, (f"The Host header {shortened(hosts[0].decode('latin-1'), 60)!r} is not a host name "
                                   "with an optional port (RFC 9110 §7.2); send the service's name.")
        elif scope["type"] == "http" and _upgrade_with_body(scope["headers"]):
            status, detail = 400, ("The request asks to switch protocols (Upgrade: h2c, as curl --http2 sends), which "
                                   "this service does not; its body cannot be read past that. Send it as plain "
                                   "HTTP/1.1 (curl --http1.1).")
        elif any(coding != "chunked" for coding in codings):
            status, detail = 501, (f"The request body is sent with Transfer-Encoding {shortened(', '.join(codings), 60)!r}; "
                                   "the service reads chunked alone: send the body uncompressed.")
        if not status:
            await self.app(scope, receive, send)
        elif scope["type"] == "websocket":
            await send({"type": "websocket.close", "code": 1008})  # before the handshake: a 403 to the client
        else:
            await send_problem(send, status, *HTTP_TITLES[status], detail, scope.get("state", {}).get("request_id"),
                                close=True, instance=scope.get("path"))


# Probes and scrapers reach a replica by its address (Kubernetes sends the pod's IP as Host); they hold no data.
PROBES = ("/health/", "/v2/health/", "/metrics")


def _upgrade_with_body(headers: list[tuple[bytes, bytes]]) -> bool:
    """An Upgrade other than to WebSocket on a request with a body: uvicorn's parser stops at the upgrade and
    the app would read an empty or broken body (a GET with it is served: it has no body to lose)."""
    upgrade = any(k == b"upgrade" and v.strip().lower() != b"websocket" for k, v in headers)
    body = any((k == b"content-length" and v.strip() not in (b"", b"0")) or k == b"transfer-encoding"
               for k, v in headers)
    return upgrade and body


class AllowedHostsMiddleware:
    """Only requests whose Host is one of GESTURE_ALLOWED_HOSTS ("*.example.com" for a domain's hosts).

    A page that rebinds its own name to the service's address (DNS rebinding) reaches it same-origin, so neither
    CORS nor the live Origin check stops it; the Host it sends still names the page's domain.
    """

    def __init__(self, app: ASGIApp, hosts: list[str]) -> None:
        self.app = app
        self.hosts = [host.lower().removeprefix("[").removesuffix("]") for host in hosts]  # "[::1]" names ::1

    def allowed(self, host_header: str) -> bool:
        host = host_header.lower()
        if host.startswith("["):  # an IPv6 literal, then nothing or a port: "[::1]evil.com" names no host
            literal, closed, port = host[1:].partition("]")
            host = literal if closed and (port == "" or (port.startswith(":") and port[1:].isdigit())) else ""
        else:
            host = host.rsplit(":", 1)[0]
        return bool(host) and any(host == pattern or (pattern.startswith("*.") and host.endswith(pattern[1:]))
                                  for pattern in self.hosts)

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        host = Headers(scope=scope).get("host", "") if scope["type"] in ("http", "websocket") else ""
        if scope["type"] not in ("http", "websocket") or scope.get("path", "").startswith(PROBES) or self.allowed(host):
            await self.app(scope, receive, send)
            return
        if scope["type"] == "websocket":
            await send({"type": "websocket.close", "code": 1008})  # before the handshake: a 403 to the client
            return
        code, title = HTTP_TITLES[400]
        await send_problem(send, 400, code, title, f"The Host {shortened(host, 60)!r} is not one this service answers to "
                            "(GESTURE_ALLOWED_HOSTS); use the service's own name.", scope.get("state", {}).get("request_id"),
                            instance=scope.get("path"))
