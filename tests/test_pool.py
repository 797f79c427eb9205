"""The bounded inference pool: admission, release, and cancelled waiters giving their place back."""

from __future__ import annotations

import asyncio
import threading

import pytest

from app.errors import ServiceBusy
from app.pool import InferencePool


def test_pool_full_raises_busy_and_frees_places_after_work() -> None:
    async def scenario() -> None:
        pool = InferencePool(1, 1, retry_after=5)
        gate = threading.Event()
        running = asyncio.ensure_future(pool.run(gate.wait, 10))
        waiting = asyncio.ensure_future(pool.run(lambda: "second"))
        await asyncio.sleep(0.05)
        with pytest.raises(ServiceBusy) as busy:
            await pool.run(lambda: None)
        assert busy.value.extra["retry_after"] == 5
        gate.set()
        assert await running is True and await waiting == "second"
        assert pool.admitted == 0
        pool.close()

    asyncio.run(scenario())


def test_pool_cancelled_waiting_job_gives_its_place_back() -> None:
    async def scenario() -> None:
        pool = InferencePool(1, 1)
        gate = threading.Event()
        running = asyncio.ensure_future(pool.run(gate.wait, 10))
        await asyncio.sleep(0.05)
        waiting = asyncio.ensure_future(pool.run(lambda: "never"))
        await asyncio.sleep(0.05)
        assert pool.admitted == 2
        waiting.cancel()  # its request went away while it waited for the worker
        await asyncio.sleep(0.05)
        gate.set()
        await running
        assert pool.admitted == 0
        assert await pool.run(lambda: "again") == "again"  # the pool still has its full capacity
        pool.close()

    asyncio.run(scenario())
