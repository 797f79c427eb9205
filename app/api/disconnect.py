"""Stop work for a client that hung up: a whole-body request races its own disconnect.

After the body is read, the ASGI ``receive`` channel only ever yields ``http.disconnect``; waiting on it
beside the work tells us the client left, while it waits in the queue (its place is given back) or while
it runs (the worker stops at its next frame).
"""

from __future__ import annotations

import asyncio
import threading
from collections.abc import Awaitable, Callable
from typing import TypeVar

from fastapi import Request

from app.errors import Cancelled

T = TypeVar("T")


async def _disconnected(request: Request) -> None:
    while (await request.receive())["type"] != "http.disconnect":
        pass


async def unless_disconnected(request: Request, work: Callable[[Callable[[], bool]], Awaitable[T]]) -> T:
    """``await work(should_stop)``, cancelled (499) as soon as the client disconnects."""
    gone = threading.Event()
    task = asyncio.ensure_future(work(gone.is_set))
    watcher = asyncio.ensure_future(_disconnected(request))
    try:
        await asyncio.wait({task, watcher}, return_when=asyncio.FIRST_COMPLETED)
    finally:
        watcher.cancel()
        if not task.done():
            gone.set()
            task.cancel()  # a job still queued never starts; a running one sees should_stop()
            await asyncio.wait({task})  # let the cancellation reach the pool
    if task.cancelled():
        raise Cancelled("The client disconnected before the motion was ready.")
    return task.result()
