"""Batch jobs (/v1/jobs): submit many utterances, poll, cancel, delete, download results (thin over JobManager)."""

from __future__ import annotations

import asyncio
import contextlib
import json
import os
import tempfile
import zipfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Annotated, BinaryIO, Iterator
from urllib.parse import quote, urlencode

from fastapi import APIRouter, Depends, Header, Query, Request
from fastapi.responses import JSONResponse, Response, StreamingResponse
from starlette.concurrency import run_in_threadpool
from starlette.exceptions import HTTPException

from app.api.deps import (
    Authorized,
    JobsDep,
    OptionsDep,
    OwnerDep,
    RuntimeDep,
    media_type,
    multipart_problem,
    strict_query,
)
from app.api.file_responses import FileOrHeadResponse
from app.api.multipart import FieldTooLarge, MultipartError, MultipartReader, Part as MultipartPart
from app.api.schemas import JobList, JobView, multipart_body, problem_responses
from app.errors import STORAGE_RETRY_SECONDS, InvalidJob, JobNotFound, OverLimit, ServiceBusy, StorageFull, storage_full
from app.jobs.files import RESULT_SUFFIX
from app.jobs.manager import JobManager, Part
from app.jobs.models import STATUSES, Job
from app.service import MEDIA_TYPES

router = APIRouter(prefix="/v1", tags=["jobs"], dependencies=[Authorized])

SUBMIT_BODY = multipart_body({
    "audio": {"type": "array", "items": {"type": "string", "format": "binary"},
              "description": "WAV files, one per item; the file name's stem names the item."},
    "transcript": {"type": "array", "items": {"type": "string", "format": "binary"},
                   "description": "Transcripts (any format /v1/gestures reads), paired with the audio of the same "
                   "stem (a.wav + a.json); an audio without one runs on the silence vector."},
}, required=["audio"])


def job_view(job: Job) -> JobView:
    base = f"/v1/jobs/{job.id}"
    items = [{"name": i.name, "status": i.status, "duration": i.duration, "transcript": i.has_transcript,
              "seed": i.seed, "attempts": i.attempts, "started": i.started, "finished": i.finished,
              "error": i.error, "result": f"{base}/items/{quote(i.name)}" if i.status == "succeeded" else None,
              "note": None if i.has_transcript else "No transcript part named like this audio: the item runs on "
                                                      "the silence vector.",
              "transcript_read": i.transcript_read if i.status == "succeeded" else None}
             for i in job.items]
    return JobView(id=job.id, status=job.status, created=job.created, started=job.started, finished=job.finished,
                   options=job.options, counts=job.counts(), items=items,  # type: ignore[arg-type]
                   links={"self": base, "results": f"{base}/results.zip"})


def _idempotency_key(values: list[str]) -> str | None:
    """The header is a structured-field string ("..."); bare tokens are accepted too. Sent twice, it names no
    one job, so it is refused rather than one of the two guessed."""
    if not values:
        return None
    if len(values) > 1:
        raise InvalidJob(f"The request has {len(values)} Idempotency-Key headers; send exactly one.")
    key = values[0].strip()
    if len(key) >= 2 and key[0] == key[-1] == '"':
        key = key[1:-1]
    if not key or len(key) > 255 or not all(32 < ord(c) < 127 for c in key):
        raise InvalidJob("The Idempotency-Key must be 1–255 visible ASCII characters, e.g. a UUID.")
    return key


FEED_BYTES = 1 << 20  # the body is parsed a megabyte at a time, off the event loop (file parts spool to disk)
SPOOL_BYTES = 1 << 20  # a submission's file parts are held in memory up to this in all, then in a temporary file
FIELD_BYTES = 64 * 1024  # a job has no text fields: past this one is refused without reading more of it


async def _parts(request: Request, max_items: int) -> tuple[list[Part], MultipartReader]:
    """The submission's file parts, streamed to spooled files by the parser /v1/gestures uses."""
    if media_type(request) != "multipart/form-data":
        content_type = request.headers.get("content-type", "")
        raise HTTPException(415, "Send multipart/form-data with 'audio' file parts (and 'transcript' parts paired "
                                 f"by file name); got {content_type[:100] or 'no content type'}.")
    try:
        reader = MultipartReader(request.headers.get("content-type", ""), max_files=2 * max_items + 2, max_fields=8,
                                 max_field_bytes=FIELD_BYTES,
                                 spool=tempfile.SpooledTemporaryFile(max_size=SPOOL_BYTES))  # type: ignore[arg-type]
    except MultipartError as exc:
        raise HTTPException(400, multipart_problem(str(exc))) from exc
    try:
        pending = bytearray()
        async for chunk in request.stream():  # the body limit's 413 and the stall's 408 are raised from here
            pending += chunk
            if len(pending) >= FEED_BYTES:
                await run_in_threadpool(reader.feed, bytes(pending))
                pending.clear()
        await run_in_threadpool(reader.feed, bytes(pending))
        found = [_file_part(part) for part in await run_in_threadpool(reader.finish)]
    except BaseException as exc:
        reader.close()  # the one place the spool is given up on a failure
        problem = _submission_problem(exc, max_items)
        if problem is None:
            raise
        raise problem from exc
    return found, reader


def _file_part(part: MultipartPart) -> Part:
    if part.name not in ("audio", "transcript"):
        raise InvalidJob(f"Unknown part {part.name!r}: a job takes only 'audio' and 'transcript' file parts.")
    if part.file is None:
        raise InvalidJob(f"'{part.name}' must be a file part with a file name (curl -F {part.name}=@name.ext); "
                         "the name pairs audio with its transcript.")
    return Part(part.name, part.filename or "", part.file, part.content_type)


def _submission_problem(exc: BaseException, max_items: int) -> Exception | None:
    """The client's problem for a failure while a submission was read (None: raise the failure as it is)."""
    if isinstance(exc, FieldTooLarge):
        return InvalidJob("A job takes only 'audio' and 'transcript' file parts (curl -F audio=@a.wav -F "
                          "transcript=@a.json), not text fields.")
    if isinstance(exc, MultipartError):
        why = str(exc)
        if why.startswith("Too many files"):  # a limit, as 101 audio parts is
            return OverLimit(f"The job has more than {2 * max_items + 2} file parts; a job takes up to {max_items} "
                             "audio parts, each with at most one transcript. Split it into several jobs.",
                             limit=max_items)
        if why.startswith("Too many fields"):  # not a limit to raise: the job has no text fields at all
            return HTTPException(400, "The job has many text fields; it takes only 'audio' and 'transcript' file "
                                      "parts (curl -F audio=@a.wav -F transcript=@a.json).")
        return HTTPException(400, multipart_problem(why))
    if isinstance(exc, OSError) and storage_full(exc) is not None:
        return StorageFull(f"The service's temporary directory (TMPDIR), where job uploads are spooled, is full; "
                           f"retry after {STORAGE_RETRY_SECONDS} s, or ask the operator to give it more space.",
                           retry_after=STORAGE_RETRY_SECONDS)
    return None


@router.post(
    "/jobs", operation_id="createJob", summary="Submit a batch job", status_code=202, response_model=JobView,
    openapi_extra={"requestBody": SUBMIT_BODY},
    responses={202: {"description": "Accepted; poll Location.",
                     "headers": {"Location": {"schema": {"type": "string"}},
                                 "Retry-After": {"schema": {"type": "integer"}}}},
               **problem_responses(400, 401, 404, 408, 409, 413, 415, 422, 503)},
)
async def create_job(request: Request, options: OptionsDep, jobs: JobsDep, owner: OwnerDep, runtime: RuntimeDep,
                     idempotency_key: Annotated[str | None, Header(
                         description="Same key and payload: the same job; another payload: 422.")] = None,
                     ) -> JSONResponse:
    """Audio parts (and transcripts paired by file stem) with the query options of /v1/gestures."""
    # ``idempotency_key`` documents the header in the OpenAPI contract; it is read here with getlist, which
    # sees a header sent twice (the parameter holds only one of them).
    key = _idempotency_key(request.headers.getlist("idempotency-key"))
    jobs.check_model(options.model)  # before the body is read, as the capacity
    await asyncio.to_thread(jobs.check_capacity)
    # Each submission being read holds up to GESTURE_MAX_JOB_UPLOAD_BYTES spooled to disk: bound how many.
    most = runtime.settings.max_job_uploads
    if runtime.job_uploads >= most:
        raise ServiceBusy(f"{most} job submissions are being uploaded, the most this service reads at once "
                          "(GESTURE_MAX_JOB_UPLOADS); retry shortly.", retry_after=jobs.limits.retry_after)
    runtime.job_uploads += 1  # the event loop is one thread: no lock needed
    try:
        parts, reader = await _parts(request, jobs.limits.max_items)
        try:
            job, created = await asyncio.to_thread(jobs.accept, owner, options, parts, key)
        finally:
            reader.close()
    finally:
        runtime.job_uploads -= 1
    waiting = sum(i.duration for i in job.items)
    headers = {"Location": f"/v1/jobs/{job.id}", "Retry-After": str(max(1, min(30, round(waiting / 20))))}
    if not created:
        headers["Idempotent-Replayed"] = "true"
    return JSONResponse(job_view(job).model_dump(), status_code=202, headers=headers)


@router.get("/jobs", operation_id="listJobs", summary="List your jobs", response_model=JobList,
            responses=problem_responses(401, 422), dependencies=[Depends(strict_query("status", "limit", "offset"))])
async def list_jobs(jobs: JobsDep, owner: OwnerDep,
                    status: Annotated[str | None, Query(description="Only jobs in this state.",
                                                        pattern="^(" + "|".join(STATUSES) + ")$")] = None,
                    limit: Annotated[int, Query(ge=1, le=100)] = 20,
                    offset: Annotated[int, Query(ge=0, le=1_000_000)] = 0) -> JobList:
    """Newest first, ``limit`` at a time."""
    page, total = await asyncio.to_thread(jobs.page, owner, status, limit, offset)
    following = None
    if offset + limit < total:
        query = {"limit": limit, "offset": offset + limit} | ({"status": status} if status else {})
        following = "/v1/jobs?" + urlencode(query)  # relative: the Host header is not echoed
    return JobList(jobs=[job_view(j) for j in page], total=total, limit=limit, offset=offset, next=following)


@router.get("/jobs/{job_id}", operation_id="getJob", summary="A job's status", response_model=JobView,
            responses=problem_responses(401, 404))
async def get_job(job_id: str, jobs: JobsDep, owner: OwnerDep) -> JobView:
    """Status, counts, times, and per item its status, error and result link."""
    return job_view(await asyncio.to_thread(jobs.get, owner, job_id))


@router.post("/jobs/{job_id}/cancel", operation_id="cancelJob", summary="Cancel a job", response_model=JobView,
             responses=problem_responses(401, 404, 409))
async def cancel_job(job_id: str, jobs: JobsDep, owner: OwnerDep) -> JobView:
    """Queued items are cancelled at once, running ones at their next frame; finished results stay."""
    return job_view(await asyncio.to_thread(jobs.cancel, owner, job_id))


@router.delete("/jobs/{job_id}", operation_id="deleteJob", summary="Delete a job and its results",
               status_code=204, response_class=Response, responses=problem_responses(401, 404))
async def delete_job(job_id: str, jobs: JobsDep, owner: OwnerDep) -> Response:
    await asyncio.to_thread(jobs.delete, owner, job_id)
    return Response(status_code=204)


@router.get("/jobs/{job_id}/items/{name}", operation_id="getJobItem", summary="One item's result",
            response_class=Response,
            responses={200: {"description": "The motion in the job's format, byte for byte what /v1/gestures "
                                            "returns for the same audio, transcript, options and seed.",
                             "content": {"text/plain": {"schema": {"type": "string"}},
                                         "application/json": {"schema": {"type": "object"}},
                                         "application/x-ndjson": {"schema": {"type": "string"}},
                                         "text/event-stream": {"schema": {"type": "string"}}}},
                       **problem_responses(401, 404, 409)})
async def get_job_item(job_id: str, name: str, jobs: JobsDep, owner: OwnerDep) -> Response:
    item, path = await asyncio.to_thread(jobs.result, owner, job_id, name)
    fmt = next(f for f, suffix in RESULT_SUFFIX.items() if item.result and item.result.endswith(suffix))
    headers = dict(item.headers) | {"Content-Disposition": _attachment(item.result or "")}
    return FileOrHeadResponse(path, media_type=MEDIA_TYPES[fmt], headers=headers)


def _attachment(name: str) -> str:
    """RFC 6266: the name as is when it is ASCII (item names hold no quotes); else an ASCII stand-in for
    clients that read only ``filename`` (curl -J) and the real name, UTF-8, in ``filename*``."""
    if name.isascii():
        return f'attachment; filename="{name}"'
    stand_in = "".join(c if c.isascii() else "_" for c in name)
    return f"attachment; filename=\"{stand_in}\"; filename*=utf-8''{quote(name)}"


@router.get("/jobs/{job_id}/results.zip", operation_id="getJobResults", summary="All results as a zip",
            response_class=Response,
            responses={200: {"description": "Every succeeded item's result and job.json (the job's status).",
                             "content": {"application/zip": {"schema": {"type": "string", "format": "binary"}}}},
                       **problem_responses(401, 404, 503)})
async def get_job_results(job_id: str, jobs: JobsDep, owner: OwnerDep, request: Request) -> Response:
    disposition = {"Content-Disposition": f'attachment; filename="job-{job_id}.zip"'}
    if getattr(request.state, "head", False):  # HEAD builds nothing; the length is known once the zip is kept
        return await asyncio.to_thread(_results_zip_head, jobs, owner, job_id, disposition)
    if _ZIPS.waiting >= MAX_WAITING_ZIPS:
        raise ServiceBusy(f"{MAX_WAITING_ZIPS} result zips are waiting to be built; retry shortly.", retry_after=5)
    _ZIPS.waiting += 1  # the event loop is one thread: no lock needed
    try:
        archive = await asyncio.get_running_loop().run_in_executor(_ZIPS.builder, _open_results_zip, jobs, owner,
                                                                   job_id)
    finally:
        _ZIPS.waiting -= 1
    size = os.fstat(archive.fileno()).st_size
    return StreamingResponse(_chunks(archive), media_type="application/zip",
                             headers=disposition | {"Content-Length": str(size)})


def _results_zip_head(jobs: JobManager, owner: str, job_id: str, headers: dict[str, str]) -> Response:
    """The zip's headers without building it; its length only when a finished job's zip is kept (RFC 9110 lets a
    HEAD leave out what only making the content would tell)."""
    job = jobs.get(owner, job_id)
    kept = jobs.files.folder(job.id) / RESULTS_ZIP
    response = Response(media_type="application/zip", headers=headers)
    del response.headers["Content-Length"]
    if job.finished is not None:
        with contextlib.suppress(FileNotFoundError):  # not built yet, or the job deleted meanwhile
            response.headers["Content-Length"] = str(kept.stat().st_size)
    return response


class _ZipBuilder:
    """One zip is built at a time, on a thread of its own: downloads of big jobs queue here, not in the pool that
    job status, submit and cancel run on; past MAX_WAITING_ZIPS the answer is 503."""

    def __init__(self) -> None:
        self.builder = ThreadPoolExecutor(1, thread_name_prefix="results-zip")
        self.waiting = 0


_ZIPS = _ZipBuilder()
MAX_WAITING_ZIPS = 8
RESULTS_ZIP = "results.zip"  # a finished job's zip, kept beside its results


def _chunks(archive: BinaryIO) -> Iterator[bytes]:
    with archive:
        while chunk := archive.read(1 << 20):
            yield chunk


def _open_results_zip(jobs: JobManager, owner: str, job_id: str) -> BinaryIO:
    """The zip of every succeeded result and job.json, open for reading; built on disk, not in memory.

    The file is open before anything can remove it, so a delete of the job meanwhile does not cut the download;
    a delete during the build is the 404 it would have been a moment later.
    """
    job = jobs.get(owner, job_id)
    folder = jobs.files.folder(job.id)
    kept = folder / RESULTS_ZIP
    final = job.finished is not None  # no item will change any more
    try:
        if final and kept.is_file():
            return open(kept, "rb")  # noqa: SIM115 (closed by _chunks)
        handle, temporary = tempfile.mkstemp(dir=folder, prefix=f".{RESULTS_ZIP}.", suffix=".partial")
    except FileNotFoundError as exc:
        raise JobNotFound(f"Job {job_id} was deleted meanwhile.") from exc
    try:
        with os.fdopen(handle, "wb") as out, zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED, compresslevel=1) as archive:
            archive.writestr("job.json", json.dumps(job_view(job).model_dump(), indent=2))
            for item in job.items:
                path = jobs.files.result(job.id, item.result) if item.result else None
                if item.status == "succeeded" and path is not None and path.is_file():
                    archive.write(path, item.result)
        result = open(temporary, "rb")  # noqa: SIM115 (closed by _chunks)
        if final:
            os.replace(temporary, kept)
        return result
    except FileNotFoundError as exc:  # the job's folder went while the zip was being written
        raise JobNotFound(f"Job {job_id} was deleted meanwhile.") from exc
    finally:
        Path(temporary).unlink(missing_ok=True)  # a running job's zip lives only as long as its download
