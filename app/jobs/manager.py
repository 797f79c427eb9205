"""Batch jobs without HTTP: accept a submission, look jobs up for their owner, cancel, delete, find results.

Accepting is ordered so that nothing half-made is ever visible or lost: the parts are copied to a
staging folder (hashed on the way for the idempotency fingerprint), the WAV headers are checked, the
folder is renamed to the job's, the job document is inserted, and only then are its items enqueued.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import logging
import secrets
import shutil
import time
import unicodedata
import uuid
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import BinaryIO

from app.errors import (
    Conflict,
    GestureError,
    IdempotencyKeyReused,
    InvalidJob,
    JobItemNotFound,
    JobNotFound,
    OverLimit,
    ServiceBusy,
    shortened,
)
from app.jobs.files import RESULT_SUFFIX, JobFiles
from app.jobs.models import ACTIVE, TERMINAL, Item, Job
from app.jobs.queue import ItemQueue
from app.jobs.store import JobStore
from app.service import SEED_LIMIT, GestureOptions
from app.speech.audio import probe_wav
from app.speech.transcripts import as_declared, transcript_too_large

log = logging.getLogger("app.jobs")
# A stem is a file name without its folder, as people name recordings ("Take 1 (final)", "entrevista_José",
# "नमस्ते", "🎤 take 2"): letters, digits, marks and symbols of any script (emoji too), spaces and the
# punctuation that is safe in a URL path, a zip and on Windows (no / \ : * ? " < > | # %); not starting with a
# dot, a space, a mark or a joiner, not ending with a dot, a space or a joiner (Windows drops the first two),
# not one of Windows' device names, and short enough in UTF-8 for every file system (255 bytes a name, with
# the suffixes the service adds).
_STEM_PUNCTUATION = frozenset("-_.,()[]+&'!@=~ ")
_WINDOWS_DEVICES = frozenset({"con", "prn", "aux", "nul", *(f"{port}{n}" for port in ("com", "lpt") for n in range(10))})
MAX_STEM_BYTES = 200
# Inside a name only: the zero-width joiner that joins emoji into one ("👩‍🔬"), and the spaces other than
# ASCII's that keyboards type (no-break, and the ideographic space of Japanese and Chinese input).
_INNER_ONLY = frozenset("\u200d\u00a0\u3000")


def usable_stem(stem: str) -> bool:
    """Whether the stem can name an item: in URLs, zip entries, file names and on Windows."""
    if not stem or len(stem.encode()) > MAX_STEM_BYTES or stem[0] in ". " or stem[-1] in ". ":
        return False
    if unicodedata.category(stem[0]).startswith("M") or _folded(stem.split(".")[0].strip()) in _WINDOWS_DEVICES:
        return False
    if stem[0] in _INNER_ONLY or stem[-1] in _INNER_ONLY:
        return False
    return all(c.isalnum() or c in _STEM_PUNCTUATION or c in _INNER_ONLY or _name_symbol(c) for c in stem)


def _name_symbol(c: str) -> bool:
    """Marks, and the symbols outside ASCII that phones and people put in names (emoji, "€", "♪")."""
    category = unicodedata.category(c)
    return category in ("Mn", "Mc", "Me") or (category in ("So", "Sk", "Sc") and not c.isascii())


def _folded(name: str) -> str:
    """The name as a case-insensitive file system or Windows may treat it: "COM¹" is COM1, "Ａ" is a, "ı" is i;
    and as it looks: joiners and variation selectors, which show nothing of their own, left out ("❤️" is ❤)."""
    folded = unicodedata.normalize("NFKC", name).casefold().replace("ı", "i")
    return "".join(c for c in folded if c not in _INVISIBLE and not 0xFE00 <= ord(c) <= 0xFE0F)


_INVISIBLE = frozenset("\u200d\u034f")  # zero-width joiner, combining grapheme joiner


RESERVED_STEM = "job"  # results.zip holds job.json beside the items' results
_CHUNK = 1 << 20


@dataclass(frozen=True)
class JobLimits:
    max_items: int = 100
    max_audio_seconds: float = 3600.0  # per job, all items together
    max_item_seconds: float = 300.0  # per item, as for POST /v1/gestures
    max_active_jobs: int = 50  # queued or running; beyond it 503
    retry_after: int = 5
    max_transcript_bytes: int = 2 * 1024 * 1024  # per transcript part, as for POST /v1/gestures
    max_item_bytes: int = 50 * 1024 * 1024  # per audio part: a whole request's body may be no more


@dataclass(frozen=True)
class Part:
    """One uploaded file of a submission: its form field, its file name as sent, and its content."""

    field: str  # "audio" or "transcript"
    filename: str
    file: BinaryIO
    content_type: str = ""  # the part's Content-Type: a transcript's may declare its charset


def stem_of(filename: str) -> str:
    """The pairing name: the file name without its last suffix ("take 1.wav" → "take 1")."""
    return filename.rsplit(".", 1)[0] if "." in filename[1:] else filename


def pair_parts(parts: list[Part], max_items: int) -> list[tuple[str, Part, Part | None]]:
    """(name, audio, transcript or None) per audio stem; a 422 naming every part that does not fit."""
    audio: dict[str, Part] = {}
    transcripts: dict[str, Part] = {}
    problems: list[str] = []
    folded: dict[tuple[str, str], str] = {}  # names equal but for case collide in a zip opened on macOS or Windows
    for part in parts:
        stem = unicodedata.normalize("NFC", stem_of(part.filename))  # "é" is one character, as macOS may not send it
        if not part.filename or "/" in part.filename or "\\" in part.filename or not usable_stem(stem):
            problems.append(f"{part.field} file name {shortened(part.filename, 140)!r} is not usable as an item name "
                            "(send a file name of letters, digits, spaces and . _ - ( ) [ ] , + & ' ! @ = ~, up to "
                            f"{MAX_STEM_BYTES} bytes, not starting with a dot, not a Windows device name such as CON: "
                            "item names go into URLs, zip files and file names)")
            continue
        if _folded(stem) == RESERVED_STEM:
            problems.append(f"{part.field} file name {shortened(part.filename, 140)!r}: the name {RESERVED_STEM!r} is "
                            "taken by the job's own job.json in results.zip; rename the file")
            continue
        seen = audio if part.field == "audio" else transcripts
        if stem in seen:
            problems.append(f"two {part.field} parts share the name {stem!r}; give each item its own file name")
        elif folded.setdefault((part.field, _folded(stem)), stem) != stem:
            problems.append(f"the {part.field} parts {folded[(part.field, _folded(stem))]!r} and {stem!r} differ only "
                            "in case or in characters that show nothing, so their results would overwrite each other "
                            "when the zip is unpacked on macOS or Windows, or look the same; rename one")
        seen[stem] = part
    problems += [f"transcript {transcripts[s].filename!r} pairs with an audio file named {s + '.wav'!r}, which "
                 "the job does not have (a transcript is named after its audio: a.wav with a.json)"
                 for s in transcripts if s not in audio]
    if problems:
        raise InvalidJob("The job's parts cannot be made into items: " + "; ".join(problems) + ".",
                         problems=problems)
    if not audio:
        raise InvalidJob("The job has no audio: send one or more file parts named 'audio' "
                         "(curl -F audio=@a.wav -F transcript=@a.json -F audio=@b.wav ...).")
    if len(audio) > max_items:
        raise OverLimit(f"The job has {len(audio)} items; the limit is {max_items}. Split it into several jobs.",
                        limit=max_items)
    return [(stem, audio[stem], transcripts.get(stem)) for stem in sorted(audio)]


def check_part_sizes(items: list[tuple[str, Part, Part | None]], limits: JobLimits) -> None:
    """The limits of POST /v1/gestures on each part, checked before anything is stored: an item is decoded as a
    request is, so it may be no larger than one (the worker's memory is bounded as the service's is)."""
    for name, audio, transcript in items:
        size = audio.file.seek(0, 2)
        audio.file.seek(0)
        if size > limits.max_item_bytes:
            raise OverLimit(f"Item {name!r}: the WAV is {size:,} bytes, over the {limits.max_item_bytes:,} a request "
                            "may send (GESTURE_MAX_UPLOAD_BYTES); send a mono or lower-rate WAV, or split the "
                            "recording.", limit=limits.max_item_bytes, item=name)
        if transcript is not None:
            size = transcript.file.seek(0, 2)
            transcript.file.seek(0)
            if size > limits.max_transcript_bytes:
                raise transcript_too_large(size, limits.max_transcript_bytes, transcript.filename)


class JobManager:
    """The job API's logic over a store, a queue and the data directory."""

    def __init__(self, store: JobStore, queue: ItemQueue, files: JobFiles, limits: JobLimits,
                 check_model: Callable[[str | None], None] = lambda name: None) -> None:
        self.store = store
        self.queue = queue
        self.files = files
        self.limits = limits
        self.check_model = check_model  # raises ModelNotFound / ModelNotReady before anything is stored

    # -- accepting ----------------------------------------------------------------------------------

    def check_capacity(self) -> None:
        """503 before the upload is read when the queue already holds the most jobs allowed."""
        active = sum(row.status in ACTIVE for row in self.store.index())
        if active >= self.limits.max_active_jobs:
            raise self._busy(active)

    def _busy(self, active: int) -> ServiceBusy:
        return ServiceBusy(f"{active} jobs are queued or running, the most this service holds; retry after "
                           f"{self.limits.retry_after} s.", retry_after=self.limits.retry_after)

    def accept(self, owner: str, options: GestureOptions, parts: list[Part],
               idempotency_key: str | None = None) -> tuple[Job, bool]:
        """(the job, True if it is new); blocking (copies and hashes files)."""
        self.check_model(options.model)
        self.check_capacity()
        items = pair_parts(parts, self.limits.max_items)
        check_part_sizes(items, self.limits)
        staging = self.files.root / f".staging-{uuid.uuid4().hex}"
        try:
            digest = hashlib.sha256(json.dumps(asdict(options), sort_keys=True).encode())
            for name, audio, transcript in items:
                digest.update(b"\0item\0" + name.encode())
                digest.update(_copy(audio.file, staging / "input" / f"{name}.wav"))
                if transcript is not None:
                    digest.update(b"\0transcript\0" + _copy(_as_utf8(transcript), staging / "input" / f"{name}.transcript"))
            fingerprint = digest.hexdigest()
            if idempotency_key is not None:
                earlier = self._claim_key(owner, idempotency_key, fingerprint)
                if earlier is not None:
                    return earlier, False
            try:
                job = self._make_job(owner, options, items, staging, idempotency_key)
            except BaseException:
                if idempotency_key is not None:
                    self.store.drop_key(owner, idempotency_key)
                raise
        finally:
            shutil.rmtree(staging, ignore_errors=True)
        return job, True

    def _claim_key(self, owner: str, key: str, fingerprint: str) -> Job | None:
        record = self.store.claim_key(owner, key, fingerprint, now=time.time(), stale_after=120.0)
        if record is None:
            return None
        if record.job_id is None:
            raise Conflict(f"A request with the Idempotency-Key {key!r} is still being accepted; retry in a moment.",
                           retry_after=1)
        if record.fingerprint != fingerprint:
            raise IdempotencyKeyReused(
                f"The Idempotency-Key {key!r} was used for a different request (other files or options); "
                "send a new key for a new job.")
        job = self.store.get(record.job_id)
        if job is None:  # the job expired or was deleted: the key is free again
            self.store.drop_key(owner, key)
            return self._claim_key(owner, key, fingerprint)
        return job

    def _make_job(self, owner: str, options: GestureOptions, items: list[tuple[str, Part, Part | None]],
                  staging: Path, idempotency_key: str | None) -> Job:
        job_items: list[Item] = []
        total = 0.0
        for name, _, transcript in items:
            try:
                info = probe_wav(staging / "input" / f"{name}.wav", max_duration=self.limits.max_item_seconds)
            except GestureError as exc:
                raise type(exc)(f"Item {name!r}: {exc.detail}", item=name, **exc.extra) from exc
            total += info.duration
            seed = options.seed if options.seed is not None else secrets.randbelow(SEED_LIMIT)
            job_items.append(Item(name=name, seed=seed, duration=round(info.duration, 6),
                                  has_transcript=transcript is not None))
        if total > self.limits.max_audio_seconds:
            raise OverLimit(f"The job's audio is {total:.1f} s in all; the limit is "
                            f"{self.limits.max_audio_seconds:g} s per job. Split it into several jobs.",
                            limit=self.limits.max_audio_seconds)
        job = Job(id=uuid.uuid4().hex, owner=owner, options=asdict(options), items=job_items,
                  idempotency_key=idempotency_key)
        folder = self.files.folder(job.id)
        folder.parent.mkdir(parents=True, exist_ok=True)
        staging.rename(folder)
        try:
            inserted = self.store.insert(job, max_active=self.limits.max_active_jobs)
        except BaseException:
            self.files.remove(job.id)
            raise
        if not inserted:  # other submissions filled the queue while this one was read
            self.files.remove(job.id)
            raise self._busy(self.limits.max_active_jobs)
        # The job exists from here on: a failure below must not turn into an error (a retry would make a
        # second job). An item that was not enqueued is enqueued by the reaper; an unbound key is retried.
        try:
            if idempotency_key is not None:
                self.store.bind_key(owner, idempotency_key, job.id)
            for item in job.items:
                self.queue.put(job.id, item.name)
        except Exception:
            log.exception("job stored but not all of it enqueued; the reaper takes it up", extra={"job": job.id})
        log.info("job accepted", extra={"job": job.id, "items": len(job.items), "audio_seconds": round(total, 2)})
        return job

    # -- reading and changing -----------------------------------------------------------------------

    def get(self, owner: str, job_id: str) -> Job:
        job = self.store.get(job_id) if _looks_like_id(job_id) else None
        if job is None or job.owner != owner:
            raise JobNotFound(f"There is no job {shortened(job_id)!r} (it may have expired or been deleted); "
                              "list yours with GET /v1/jobs.")
        return job

    def page(self, owner: str, status: str | None, limit: int, offset: int) -> tuple[list[Job], int]:
        rows = [r for r in self.store.index() if r.owner == owner and (status is None or r.status == status)]
        return self.store.get_many([r.id for r in rows[offset:offset + limit]]), len(rows)

    def cancel(self, owner: str, job_id: str) -> Job:
        self.get(owner, job_id)

        def change(job: Job) -> None:
            if job.status in TERMINAL and not job.cancel_requested:  # checked inside the atomic update
                raise Conflict(f"Job {job_id} has already {job.status}; there is nothing to cancel.",
                               state=job.status)
            now = time.time()
            job.cancel_requested = True
            for item in job.items:
                if item.status == "queued":
                    item.status, item.finished = "cancelled", now
            job.touch_times(now)  # running items stop at their next frame and become cancelled

        updated = self.store.update(job_id, change)
        if updated is None:
            raise JobNotFound(f"Job {job_id} was deleted meanwhile.")
        log.info("job cancelled", extra={"job": job_id})
        return updated[0]

    def delete(self, owner: str, job_id: str) -> None:
        """Cancel what still runs, forget the job, remove its files."""
        job = self.get(owner, job_id)
        if job.status in ACTIVE:
            with contextlib.suppress(Conflict):  # it finished meanwhile: nothing left to stop
                self.cancel(owner, job_id)
        self.store.delete(job_id)
        self.files.remove(job_id)
        log.info("job deleted", extra={"job": job_id})

    def result(self, owner: str, job_id: str, name: str) -> tuple[Item, Path]:
        job = self.get(owner, job_id)
        # By item name, or by its result's file name ("a" or "a.bvh"); another suffix is not that item.
        suffix = RESULT_SUFFIX.get(str(job.options.get("format", "bvh")), "")
        name = unicodedata.normalize("NFC", name)  # as the names were made at submission
        item = job.item(name) or (job.item(name.removesuffix(suffix)) if suffix and name.endswith(suffix) else None)
        if item is None:
            names = ", ".join(i.name for i in job.items[:20])
            raise JobItemNotFound(f"Job {job_id} has no item {shortened(name)!r}; its items are: {names}.")
        if item.status != "succeeded" or item.result is None:
            raise Conflict(f"Item {item.name!r} is {item.status}; its result exists once it has succeeded.",
                           state=item.status)
        return item, self.files.result(job_id, item.result)

    def counts(self) -> dict[str, int]:
        out = {s: 0 for s in ("queued", "running", "succeeded", "failed", "cancelled")}
        for row in self.store.index():
            out[row.status] = out.get(row.status, 0) + 1
        return out


def _as_utf8(transcript: Part) -> BinaryIO:
    """A transcript whose part declares a charset (type=text/plain;charset=shift_jis), as the UTF-8 the worker
    reads; any other as it is (its size was checked before)."""
    if "charset" not in transcript.content_type.lower():
        return transcript.file
    try:
        text = as_declared(transcript.file.read(), transcript.content_type)
    except GestureError as exc:
        raise type(exc)(f"Transcript {transcript.filename!r}: {exc.detail}") from exc
    transcript.file.seek(0)
    return transcript.file if isinstance(text, bytes) else io.BytesIO(text.encode("utf-8"))


def _looks_like_id(job_id: str) -> bool:
    return len(job_id) == 32 and all(c in "0123456789abcdef" for c in job_id)


def _copy(source: BinaryIO, path: Path) -> bytes:
    """Copy an upload to ``path`` in chunks; returns the sha256 of its bytes."""
    path.parent.mkdir(parents=True, exist_ok=True)
    digest = hashlib.sha256()
    source.seek(0)
    with open(path, "wb") as out:
        while chunk := source.read(_CHUNK):
            digest.update(chunk)
            out.write(chunk)
    return digest.digest()


__all__ = ["JobLimits", "JobManager", "Part", "pair_parts", "stem_of"]
