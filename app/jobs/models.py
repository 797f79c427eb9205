"""Job and item documents: plain dataclasses that round-trip through JSON, the same for every job store.

The store keeps one document per job (items inside), so every state change is one atomic
read-modify-write of one record, whichever backend holds it (SQLite row or Redis key).
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field, fields
from typing import Any, Literal

Status = Literal["queued", "running", "succeeded", "failed", "cancelled"]
STATUSES: tuple[Status, ...] = ("queued", "running", "succeeded", "failed", "cancelled")
TERMINAL: frozenset[str] = frozenset({"succeeded", "failed", "cancelled"})
ACTIVE: frozenset[str] = frozenset({"queued", "running"})


@dataclass
class Item:
    """One audio stem of a job: its input files, seed, state and result."""

    name: str
    seed: int
    duration: float  # seconds of audio, from the WAV header at submission
    has_transcript: bool
    status: Status = "queued"
    error: dict[str, Any] | None = None  # the problem document of a failed item
    attempts: int = 0  # claims so far; a worker that died counts as one
    worker: str | None = None
    lease_until: float | None = None  # epoch seconds; a running item past it lost its worker
    started: float | None = None
    finished: float | None = None
    result: str | None = None  # file name under the job's results folder
    headers: dict[str, str] = field(default_factory=dict)  # X-Gesture-* of the result
    transcript_read: dict[str, Any] | None = None  # format, words, skipped: what the run read from the transcript


@dataclass
class Job:
    """A batch: items with the options of POST /v1/gestures, owned by one API key (or nobody)."""

    id: str
    owner: str  # a digest of the API key that made it; "" when keys are off
    options: dict[str, Any]
    items: list[Item]
    created: float = field(default_factory=time.time)
    started: float | None = None
    finished: float | None = None
    cancel_requested: bool = False
    idempotency_key: str | None = None

    @property
    def status(self) -> Status:
        """Derived from the items: a cancel wins at once, then running, then the terminal mix."""
        states = [item.status for item in self.items]
        if self.cancel_requested:
            return "cancelled"
        if all(s == "queued" for s in states):
            return "queued"
        if any(s in ACTIVE for s in states):
            return "running"
        return "failed" if "failed" in states else "succeeded"

    def counts(self) -> dict[str, int]:
        return {s: sum(item.status == s for item in self.items) for s in STATUSES}

    def item(self, name: str) -> Item | None:
        return next((item for item in self.items if item.name == name), None)

    def touch_times(self, now: float) -> None:
        """Keep the job's started / finished in step with its items."""
        if self.started is None and any(item.started for item in self.items):
            self.started = min(item.started for item in self.items if item.started)
        if self.status in TERMINAL and not any(item.status == "running" for item in self.items):
            self.finished = self.finished or now
        else:
            self.finished = None

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, doc: dict[str, Any]) -> Job:
        # Fields a newer replica wrote (met during a rolling update, on a shared Redis) are left out, not a crash.
        items = [Item(**_known(Item, item)) for item in doc.get("items", [])]
        return cls(**{**_known(cls, doc), "items": items})


def _known(kind: type, doc: dict[str, Any]) -> dict[str, Any]:
    names = {f.name for f in fields(kind)}
    return {k: v for k, v in doc.items() if k in names}


__all__ = ["ACTIVE", "Item", "Job", "STATUSES", "Status", "TERMINAL"]
