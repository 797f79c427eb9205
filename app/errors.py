"""One small tree of errors, raised by the libraries and turned into problem+json by the API.

Every error carries the HTTP status it maps to and a stable machine-readable ``code`` so that
clients can branch on it; the message is written for the user and says what to change.
"""

from __future__ import annotations

import errno
import sqlite3


def shortened(text: str, limit: int = 40) -> str:
    """A client's text as a message echoes it, cut short: a 60-KB name or a 400-digit number need not come back."""
    return text if len(text) <= limit else text[:limit] + "…"


class GestureError(Exception):
    """Base of every error the service reports to a client."""

    status: int = 500
    code: str = "internal-error"
    title: str = "Internal error"

    def __init__(self, detail: str, **extra: object) -> None:
        super().__init__(detail)
        self.detail = detail
        # Extra members of the problem document (RFC 9457 allows them), e.g. {"limit": 60}.
        self.extra = extra


class InvalidAudio(GestureError):
    status = 422
    code = "invalid-audio"
    title = "The audio could not be used"


class InvalidTranscript(GestureError):
    status = 422
    code = "invalid-transcript"
    title = "The transcript could not be used"


class InvalidMotion(GestureError):
    status = 422
    code = "invalid-motion"
    title = "The motion data could not be used"


class OverLimit(GestureError):
    status = 413
    code = "over-limit"
    title = "The input is over a limit"


class ModelNotFound(GestureError):
    status = 404
    code = "model-not-found"
    title = "No such model"


class ModelNotReady(GestureError):
    status = 503
    code = "model-not-ready"
    title = "The model is not ready"


class InvalidBundle(GestureError):
    """A model bundle on disk fails its schema or hash checks; it is not served."""

    status = 500
    code = "invalid-bundle"
    title = "The model bundle is invalid"


class Unauthorized(GestureError):
    """Missing or wrong Bearer token (only when API keys are configured)."""

    status = 401
    code = "unauthorized"
    title = "Authentication required"


class OriginNotAllowed(GestureError):
    """A page of another site opened a WebSocket: browsers apply no CORS to WebSockets, so the service checks."""

    status = 403
    code = "origin-not-allowed"
    title = "The page's origin is not allowed"


class ServiceBusy(GestureError):
    """Every worker is busy and the queue is full; the client should retry after a pause."""

    status = 503
    code = "busy"
    title = "The service is busy"


class Cancelled(GestureError):
    """The work was stopped because its client left or its job was cancelled (nginx's 499)."""

    status = 499
    code = "cancelled"
    title = "The request was cancelled"


class JobNotFound(GestureError):
    """No such job, or one made with another API key (the two are not told apart)."""

    status = 404
    code = "job-not-found"
    title = "No such job"


class JobItemNotFound(JobNotFound):
    """The job exists but has no item of that name (or result file name)."""

    code = "job-item-not-found"
    title = "No such job item"


class InvalidJob(GestureError):
    """The parts of a batch submission do not pair up, or a name is not usable."""

    status = 422
    code = "invalid-job"
    title = "The job could not be accepted"


class IdempotencyKeyReused(GestureError):
    """The same Idempotency-Key came with another request (draft-ietf-httpapi-idempotency-key-header)."""

    status = 422
    code = "idempotency-key-reused"
    title = "The idempotency key belongs to another request"


class Conflict(GestureError):
    """The request conflicts with the resource's state (a key still being accepted, a finished job)."""

    status = 409
    code = "conflict"
    title = "The request conflicts with the current state"


class JobsUnavailable(GestureError):
    """The job store or queue cannot be reached (Redis down, data directory not writable)."""

    status = 503
    code = "jobs-unavailable"
    title = "Batch jobs are not available"


class StorageFull(JobsUnavailable):
    """The data directory's disk is full: nothing more can be stored until space is freed."""

    code = "storage-full"
    title = "The service's storage is full"


STORAGE_RETRY_SECONDS = 30
_FULL_ERRNOS = frozenset({errno.ENOSPC, errno.EDQUOT})


def storage_full(exc: BaseException) -> StorageFull | None:
    """The client's error for a write that failed because the disk is full (a file, or SQLite's), else None."""
    full = (isinstance(exc, OSError) and exc.errno in _FULL_ERRNOS) or (
        isinstance(exc, sqlite3.OperationalError) and getattr(exc, "sqlite_errorcode", None) == sqlite3.SQLITE_FULL)
    if not full:
        return None
    return StorageFull("The service's data directory (GESTURE_DATA_DIR) is full, so nothing can be stored; retry "
                       f"after {STORAGE_RETRY_SECONDS} s, delete finished jobs you no longer need, or ask the operator "
                       "to free space (GESTURE_JOB_RETENTION_SECONDS keeps jobs for less time).",
                       retry_after=STORAGE_RETRY_SECONDS)


class InvalidOptions(GestureError):
    """Query options that contradict each other (robot angles asked for as BVH, for one)."""

    status = 422
    code = "invalid-options"
    title = "The options do not go together"


class NotAcceptable(GestureError):
    """The client's Accept header excludes the media type of the format it asked for."""

    status = 406
    code = "not-acceptable"
    title = "Not acceptable"
