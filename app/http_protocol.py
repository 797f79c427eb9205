"""uvicorn's h11 protocol with a deadline for the request head.

uvicorn times out idle keep-alive connections but not a connection that opens and never finishes its
request line and headers (slowloris): it would stay open for ever. This protocol closes a connection
whose head is not complete ``header_timeout`` seconds after it opened or after its last response.
"""

from __future__ import annotations

import asyncio

import h11
from uvicorn.protocols.http.h11_impl import H11Protocol


class TimedH11Protocol(H11Protocol):
    header_timeout: float = 10.0
    _head_timer: asyncio.TimerHandle | None = None

    def connection_made(self, transport: asyncio.Transport) -> None:  # type: ignore[override]
        super().connection_made(transport)
        self._arm()

    def on_response_complete(self) -> None:
        super().on_response_complete()
        self._arm()  # the next request's head has the same deadline

    def connection_lost(self, exc: Exception | None) -> None:
        self._disarm()
        super().connection_lost(exc)

    def _arm(self) -> None:
        self._disarm()
        self._head_timer = self.loop.call_later(self.header_timeout, self._head_too_slow)

    def _disarm(self) -> None:
        if self._head_timer is not None:
            self._head_timer.cancel()
            self._head_timer = None

    def _head_too_slow(self) -> None:
        self._head_timer = None
        if self.conn.their_state is h11.IDLE and not self.transport.is_closing():  # no complete head yet
            self.logger.info("request head not complete in %.0f s; connection closed", self.header_timeout)
            self.transport.close()


def timed_h11(header_timeout: float) -> type[TimedH11Protocol]:
    """The protocol class for uvicorn's ``http=`` with this deadline."""
    return type("TimedH11Protocol", (TimedH11Protocol,), {"header_timeout": header_timeout})
