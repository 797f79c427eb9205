"""POST /v1/transcripts: the words the service reads from a transcript, without generating anything.

Lets a client (the viewer, for one) show the words under its timeline and check a transcript's format
before it uploads audio; the reader is the one /v1/gestures uses.
"""

from __future__ import annotations

import re
from typing import Annotated

from fastapi import APIRouter, Depends, Query, Request
from fastapi.exceptions import RequestValidationError

from app.api.deps import (
    Authorized,
    RuntimeDep,
    form_parts,
    media_type,
    strict_query,
    transcript_of,
)
from app.api.schemas import TranscriptWords, problem_responses
from app.errors import InvalidTranscript, OverLimit
from app.speech.transcripts import Transcript, as_declared, parse_transcript

router = APIRouter(prefix="/v1", tags=["transcripts"], dependencies=[Authorized])


@router.post(
    "/transcripts",
    operation_id="readTranscript",
    summary="Read a transcript's words",
    response_model=TranscriptWords,
    openapi_extra={"requestBody": {"required": True, "content": {"*/*": {"schema": {
        "type": "string", "format": "binary",
        "description": "The transcript file as the body, in any format /v1/gestures reads, or multipart/form-data "
                       "with a 'transcript' part as /v1/gestures takes it."}}}}},
    responses=problem_responses(400, 401, 408, 413, 415, 422, 503),
    dependencies=[Depends(strict_query("duration"))],
)
async def read_transcript(
    request: Request,
    runtime: RuntimeDep,
    duration: Annotated[float | None, Query(gt=0, le=86400, allow_inf_nan=False, description="Seconds of the audio it belongs to: "
                                                                      "words past it are refused as in /v1/gestures.")] = None,
) -> TranscriptWords:
    """The detected format, the words with their times, and notes on what was skipped."""
    limit = runtime.settings.max_transcript_bytes
    body = bytearray()
    async for chunk in request.stream():
        body += chunk
        if len(body) > limit:
            raise OverLimit(f"The transcript is over {limit} bytes (GESTURE_MAX_TRANSCRIPT_BYTES).", limit=limit)
    if not body.strip(b" \t\r\n\x00\xef\xbb\xbf\xff\xfe"):  # nothing, or only a byte-order mark and blanks
        raise InvalidTranscript("The request body is empty: send the transcript file itself as the body "
                                "(curl --data-binary @words.json).")
    content_type = request.headers.get("content-type", "")
    if media_type(request) == "application/x-www-form-urlencoded" and _lines_stripped(body):
        raise InvalidTranscript("The transcript has no line breaks but holds several lines' worth: `curl -d @file` "
                                "removes them. Send the file unchanged with `curl --data-binary @words.tsv`.")
    multipart = media_type(request) == "multipart/form-data"  # the form /v1/gestures takes, without the audio

    def read() -> Transcript:
        transcript = (_transcript_part(bytes(body), content_type, limit) if multipart
                      else as_declared(bytes(body), content_type))
        return parse_transcript(transcript, duration=duration, max_words=runtime.settings.max_words)

    parsed = await runtime.pool.run(read, ticket=request.state.ticket)  # the place admission took for it
    return TranscriptWords(format=parsed.format, skipped=list(parsed.skipped),
                           words=[{"word": w.word, "start": w.start, "end": w.end} for w in parsed.words])


_TIME = re.compile(rb"(?<![\w.])\d+\.\d+(?![\w.])")  # a decimal time standing alone, as TSV and CTM write them


def _lines_stripped(body: bytearray) -> bool:
    """A line-based transcript (TSV, CTM, SRT) run into one line, as curl's -d sends a file: several cue arrows,
    more tab-separated fields or more times than any one line holds. JSON and TextGrids need no line breaks."""
    if b"\n" in body or b"\r" in body:
        return False
    if body.count(b"-->") > 1 or body.count(b"\t") > 5:
        return True
    head = bytes(body[:200]).removeprefix(b"\xef\xbb\xbf").lstrip()  # a UTF-8 mark before minified JSON
    return not head.startswith((b"[", b"{")) and b"ooTextFile" not in head and len(_TIME.findall(body)) > 4


def _transcript_part(body: bytes, content_type: str, limit: int) -> bytes | str:
    """The 'transcript' part of a multipart body; an 'audio' part is refused (give ``?duration=``)."""
    parts = form_parts(body, content_type, 2, limit)
    names = [p.name for p in parts]
    if names != ["transcript"]:
        hint = ("this endpoint reads no audio: give its length as ?duration=SECONDS" if "audio" in names
                else "send one part named 'transcript' (a file or a text field)")
        raise RequestValidationError([{"loc": ("body", "transcript"), "type": "value_error", "input": None,
                                       "msg": f"The form has the parts {names}; {hint}."}])
    return transcript_of(parts[0], content_type, limit)
