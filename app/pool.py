"""A bounded pool that runs blocking inference off the event loop.

Admission is decided at once on the event loop: up to ``workers`` jobs run in threads and up to
``queue_size`` more wait; beyond that :class:`ServiceBusy` (503 + Retry-After) is raised instead of
letting latency grow without bound. Health, readiness and metrics never enter the pool, so they answer
at once under load.
"""

from __future__ import annotations

import asyncio
import contextvars
import threading
from collections import deque
from collections.abc import AsyncIterator, Callable, Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Any, ParamSpec, Protocol, TypeVar

from app.errors import ServiceBusy

P = ParamSpec("P")
T = TypeVar("T")
_DONE = object()


class Gauge(Protocol):
    def inc(self, amount: float = 1) -> None: ...
    def dec(self, amount: float = 1) -> None: ...


class _NullGauge:
    def inc(self, amount: float = 1) -> None:
        pass

    def dec(self, amount: float = 1) -> None:
        pass


class Ticket:
    """A place in the pool taken before a request's body is read, so admission bounds memory too.

    The request's job later runs on it (``run(..., ticket=t)``); a request that fails before that gives
    the place back with :meth:`release` (safe to call more than once).
    """

    def __init__(self, pool: InferencePool) -> None:
        self._pool = pool
        self.state = "held"  # held → used (a job runs on it) | released

    def use(self) -> None:
        if self.state != "held":
            raise RuntimeError(f"ticket already {self.state}")
        self.state = "used"

    def release(self) -> None:
        if self.state == "held":
            self.state = "released"
            self._pool._queued.dec()
            self._pool._release()


class InferencePool:
    """Threads for inference with a hard bound on admitted (running + waiting) jobs."""

    def __init__(
        self,
        workers: int,
        queue_size: int,
        *,
        retry_after: int = 2,
        running: Gauge | None = None,
        queued: Gauge | None = None,
        on_reject: Callable[[], None] = lambda: None,
    ) -> None:
        self.workers = workers
        self.capacity = workers + queue_size
        self.retry_after = retry_after
        self._executor = ThreadPoolExecutor(max_workers=workers, thread_name_prefix="inference")
        self._lock = threading.Lock()
        self._admitted = 0
        self._closed = False
        self._running = running or _NullGauge()
        self._queued = queued or _NullGauge()
        self._on_reject = on_reject

    @property
    def admitted(self) -> int:
        return self._admitted

    def _admit(self) -> None:
        with self._lock:
            if self._closed:
                raise ServiceBusy("The service is shutting down; retry on another instance.",
                                  retry_after=self.retry_after)
            if self._admitted >= self.capacity:
                self._on_reject()
                raise ServiceBusy(
                    f"All {self.workers} workers are busy and {self.capacity - self.workers} requests are "
                    f"waiting; retry after {self.retry_after} s.",
                    retry_after=self.retry_after,
                )
            self._admitted += 1
        self._queued.inc()

    def admit(self) -> Ticket:
        """Take a place now (ServiceBusy when full); the job that uses it comes later."""
        self._admit()
        return Ticket(self)

    def _release(self) -> None:
        with self._lock:
            self._admitted -= 1

    def _job(self, fn: Callable[P, T], *args: P.args, **kwargs: P.kwargs) -> T:
        """Runs in a worker thread: moves the job from queued to running for the gauges."""
        self._queued.dec()
        self._running.inc()
        try:
            return fn(*args, **kwargs)
        finally:
            self._running.dec()
            self._release()

    def _submit(self, fn: Callable[..., T], *args: Any, ticket: Ticket | None = None) -> asyncio.Future[T]:
        if ticket is None:
            self._admit()
        else:
            ticket.use()
        # Copy the context so logs written in the worker carry the request id.
        ctx = contextvars.copy_context()
        try:
            future = self._executor.submit(ctx.run, self._job, fn, *args)
        except RuntimeError as exc:  # executor already shut down
            self._queued.dec()
            self._release()
            raise ServiceBusy("The service is shutting down.", retry_after=self.retry_after) from exc
        # A job cancelled while it waits (its request went away) never runs _job: give its place back here.
        future.add_done_callback(self._forget_if_cancelled)
        return asyncio.wrap_future(future)

    def _forget_if_cancelled(self, future: Future[Any]) -> None:
        if future.cancelled():
            self._queued.dec()
            self._release()

    async def run(self, fn: Callable[..., T], *args: Any, ticket: Ticket | None = None) -> T:
        """Run ``fn(*args)`` in a worker; raises ServiceBusy at once when the pool is full (unless on a ticket)."""
        return await self._submit(fn, *args, ticket=ticket)

    def iterate(self, produce: Callable[[Callable[[], bool]], Iterator[T]], ticket: Ticket | None = None,
                max_buffered: int = 256) -> AsyncIterator[list[T]]:
        """Run a blocking generator in one worker; the event loop gets its items in batches.

        ``produce(should_stop)`` gets a callable that turns true when the consumer went away (client
        disconnected), so the worker stops computing frames nobody will read. Each batch is every item
        made since the consumer last looked, so a fast worker costs one wake-up and one write per batch
        rather than per item, and no item waits for another. At most ``max_buffered`` items wait: a
        slow reader makes the worker pause instead of running ahead (back-pressure). Admission happens
        here, synchronously, so a full pool raises before any response starts.
        """
        loop = asyncio.get_running_loop()
        buffer: deque[Any] = deque()
        room = threading.Condition()
        stop = threading.Event()
        waiter: list[asyncio.Future[None]] = []  # the consumer's wake-up, when it waits

        def wake() -> None:
            if waiter and not waiter[0].done():
                waiter[0].set_result(None)

        def hand_over(item: Any) -> None:
            with room:
                while len(buffer) >= max_buffered and not stop.is_set():
                    room.wait(0.5)
                buffer.append(item)
                should_wake = bool(waiter)
            if should_wake:
                loop.call_soon_threadsafe(wake)

        def pump() -> None:
            try:
                for item in produce(stop.is_set):
                    hand_over(item)
                    if stop.is_set():
                        break
            except BaseException as exc:  # handed to the consumer, which re-raises it
                hand_over(_Failure(exc))
            finally:
                hand_over(_DONE)

        future = self._submit(pump, ticket=ticket)

        async def batches() -> AsyncIterator[list[T]]:
            try:
                while True:
                    with room:
                        batch = list(buffer)
                        buffer.clear()
                        room.notify_all()
                        if not batch:
                            waiter[:] = [loop.create_future()]
                    if not batch:
                        await waiter[0]
                        waiter.clear()
                        continue
                    for index, item in enumerate(batch):
                        if item is _DONE or isinstance(item, _Failure):
                            if index:
                                yield batch[:index]
                            if isinstance(item, _Failure):
                                raise item.exc
                            await future
                            return
                    yield batch
            finally:
                stop.set()
                future.cancel()  # still queued: it never runs; running: it stops at the next item
                with room:
                    room.notify_all()

        return batches()

    def close(self, wait: bool = True) -> None:
        """Refuse new work; with ``wait`` block until running jobs end (graceful shutdown)."""
        with self._lock:
            self._closed = True
        self._executor.shutdown(wait=wait, cancel_futures=not wait)


class _Failure:
    __slots__ = ("exc",)

    def __init__(self, exc: BaseException) -> None:
        self.exc = exc
