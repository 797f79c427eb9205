"""POST /v1/gestures: speech in, motion out (thin: parse → GestureService → send)."""

from __future__ import annotations

import re

from typing import Annotated

from fastapi import APIRouter, Depends, Request
from fastapi.responses import Response, StreamingResponse

from app.api.disconnect import unless_disconnected
from app.api.deps import Authorized, OptionsDep, RuntimeDep, ServiceDep, Upload, read_upload
from app.api.schemas import multipart_body, problem_responses
from app.errors import NotAcceptable
from app.service import MEDIA_TYPES, GestureOptions


_QVALUE = re.compile(r"0(\.\d{0,3})?|1(\.0{0,3})?")  # RFC 9110 §12.4.2


def require_acceptable(accept: str | None, media_type: str, fmt: str) -> None:
    """406 when Accept excludes what ``format`` produces: the most specific range that matches it decides
    (type/subtype over type/* over */*, RFC 9110 §12.5.1), and q=0 excludes; no range matching is a 406 too."""
    if not accept or not accept.strip():
        return
    wanted = media_type.split(";")[0].strip().lower()
    ranks = {"*/*": 0, wanted.split("/")[0] + "/*": 1, wanted: 2}
    best: tuple[int, float] | None = None  # (specificity, q) of the most specific matching range
    for entry in accept.lower().split(","):
        kind, *params = [p.strip() for p in entry.split(";")]
        if kind not in ranks:
            continue
        q = 1.0
        for param in params:
            name, _, value = param.partition("=")
            if name.strip() == "q":
                value = value.strip()
                q = float(value + "0" if value.endswith(".") else value) if _QVALUE.fullmatch(value) else 1.0
        if best is None or ranks[kind] > best[0]:
            best = (ranks[kind], q)
    if best is not None and best[1] > 0:
        return
    raise NotAcceptable(f"format={fmt} produces {wanted}, which the Accept header ({accept[:100]}) excludes; "
                        f"accept {wanted} or */*, or ask for another format.")


router = APIRouter(prefix="/v1", tags=["gestures"], dependencies=[Authorized])

_TRANSCRIPT_HELP = (
    "Words with their times, as a file part or a text field, detected automatically: the service's JSON "
    "[{\"word\",\"start\",\"end\"}], GENEA 2020 / Google Speech JSON (v1, v2), GENEA 2022/23 TSV "
    "(start<TAB>end<TAB>word) and Audacity labels, Gentle JSON, Whisper / WhisperX / faster-whisper JSON, Praat "
    "TextGrid and Montreal Forced Aligner JSON, CTM (Kaldi, NeMo), whisper.cpp, AWS Transcribe, Azure Speech, Rev.ai, "
    "Deepgram, AssemblyAI, ElevenLabs, Speechmatics, IBM Watson or Vosk JSON, or SRT / WebVTT with word times (one word per cue, Whisper's highlighted words, YouTube's "
    "karaoke captions). Without it the model runs on the silence vector (X-Gesture-Transcript: none)."
)
_STREAM_HELP = (
    "One JSON object per line: a header object (type=header, same fields as the JSON body without frames), "
    "then one {\"type\":\"frame\",\"index\",\"time\",\"rotations\"[,\"positions\"]} per frame as it is "
    "generated (with robot, \"angles\" in radians instead of \"rotations\"), then {\"type\":\"end\",\"frame_count\"}."
)
_HEADERS = {
    "X-Gesture-Seed": {"description": "The seed used (the one sent, or the one the service picked).",
                       "schema": {"type": "integer"}},
    "X-Gesture-Model": {"description": "name/version of the bundle that ran.", "schema": {"type": "string"}},
    "X-Gesture-Transcript": {"description": "Detected transcript format, or 'none' (silence vector).",
                             "schema": {"type": "string"}},
    "X-Gesture-Frames": {"description": "Number of output frames.", "schema": {"type": "integer"}},
    "X-Gesture-FPS": {"description": "Output frame rate.", "schema": {"type": "integer"}},
    "X-Request-ID": {"description": "Echoed or generated request id.", "schema": {"type": "string"}},
}
REQUEST_BODY = multipart_body({
    "audio": {"type": "string", "format": "binary",
              "description": "WAV (PCM 8/16/24/32-bit, float, µ-law or A-law; 8–96 kHz; 1–8 channels)."},
    "transcript": {"description": _TRANSCRIPT_HELP,
                   "oneOf": [{"type": "string", "format": "binary"}, {"type": "string"}]},
}, required=["audio"])


async def acceptable_options(request: Request, options: OptionsDep) -> GestureOptions:
    """The query's options, with the Accept header checked against their format."""
    require_acceptable(request.headers.get("accept"), MEDIA_TYPES[options.format], options.format)
    return options


AcceptableOptions = Annotated[GestureOptions, Depends(acceptable_options)]


async def upload_for(request: Request, runtime: RuntimeDep, options: AcceptableOptions) -> Upload:
    """The upload, read only once the options are good: FastAPI skips a dependency whose own dependencies
    failed, so a wrong query or Accept, or a model that is not served, is answered before a 50-MB body is read
    (and before 100 Continue)."""
    runtime.store.get(options.model)  # ModelNotFound / ModelNotReady
    return await read_upload(request, runtime)


@router.post(
    "/gestures",
    operation_id="createGestures",
    summary="Generate gestures for speech",
    response_class=Response,
    openapi_extra={"requestBody": REQUEST_BODY},
    responses={
        200: {
            "description": "The motion in the requested format.",
            "headers": _HEADERS,
            "content": {
                # A media type object has no description (OpenAPI 3.1): it goes on the schema.
                "text/plain": {"schema": {"type": "string", "description": "format=bvh: BVH of the bundle's full "
                                                                           "skeleton, frame time 1/fps."}},
                "application/json": {"schema": {"$ref": "#/components/schemas/GestureMotion"}},
                "application/x-ndjson": {"schema": {"type": "string", "description": _STREAM_HELP}},
                "text/event-stream": {"schema": {"type": "string", "description": "The same objects as SSE "
                                                                                  "events named header, frame, end."}},
            },
        },
        **problem_responses(400, 401, 404, 406, 408, 413, 415, 422, 503),
    },
)
async def create_gestures(request: Request, options: AcceptableOptions,
                          upload: Annotated[Upload, Depends(upload_for)], service: ServiceDep) -> Response:
    """Speech (WAV + optional transcript) → BVH, JSON, or frames streamed as they are generated."""
    if options.format in ("jsonl", "sse"):
        rendered = await service.stream(upload.audio, upload.transcript, options, ticket=upload.ticket)
        assert rendered.chunks is not None
        return StreamingResponse(rendered.chunks, media_type=rendered.media_type, headers=rendered.headers)
    rendered = await unless_disconnected(
        request, lambda should_stop: service.render(upload.audio, upload.transcript, options, should_stop,
                                                    ticket=upload.ticket))
    return Response(rendered.body, media_type=rendered.media_type, headers=rendered.headers)
