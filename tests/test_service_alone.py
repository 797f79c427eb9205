"""When a request may take every core: alone in the pool, and no live session open."""

from __future__ import annotations

from pathlib import Path

from app.inference.store import ModelStore
from app.pool import InferencePool
from app.service import GestureService


def test_an_open_live_session_means_a_request_is_not_alone(tmp_path: Path) -> None:
    live = {"open": 0}
    service = GestureService(ModelStore(tmp_path), InferencePool(2, 2), busy_elsewhere=lambda: live["open"] > 0)
    assert service._alone()
    live["open"] = 1
    assert not service._alone()
    ticket, other = service.pool.admit(), service.pool.admit()
    live["open"] = 0
    assert not service._alone()  # two requests admitted: each encodes on its own worker thread
    ticket.release(), other.release()
    assert service._alone()
