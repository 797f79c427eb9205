"""Dependencies of the routers as ``Annotated`` aliases: the app's runtime, auth, query options, the upload."""

from __future__ import annotations

import asyncio
import difflib
import hashlib
import hmac
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from enum import IntEnum
from typing import TYPE_CHECKING, Annotated

from fastapi import Depends, Query, Request
from fastapi.exceptions import RequestValidationError
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from starlette.concurrency import run_in_threadpool
from starlette.datastructures import QueryParams
from starlette.exceptions import HTTPException

from app.api.multipart import FieldTooLarge, MultipartError, Part, parse_multipart, text_of
from app.errors import JobsUnavailable, OverLimit, Unauthorized, shortened
from app.speech.timed_words import DECIMAL
from app.speech.transcripts import as_declared, transcript_too_large
from app.inference.store import ModelStore
from app.jobs import JobManager, JobRunner
from app.pool import InferencePool, Ticket
from app.service import SEED_LIMIT, Format, GestureOptions, GestureService, RobotName, Rotation
from app.settings import Settings

if TYPE_CHECKING:
    from app.api.metrics import Metrics



@dataclass
class Runtime:
    """Everything one app instance owns; built by create_app, reached through ``RuntimeDep``."""

    settings: Settings
    store: ModelStore
    pool: InferencePool
    service: GestureService
    metrics: Metrics
    jobs: JobManager | None = None  # opened at startup (it touches the data directory or Redis)
    runner: JobRunner | None = None
    live_sessions: int = 0  # open WS /v1/live sessions (touched on the event loop only)
    # WS /v1/live connections whose start message is not in yet, oldest first: each one's signal to give way to a
    # newer connection, when it connected (time.monotonic) and its client address. Touched on the event loop only.
    live_starting: dict[asyncio.Event, tuple[float, str]] = field(default_factory=dict)
    job_uploads: int = 0  # POST /v1/jobs bodies being read (touched on the event loop only)


async def get_runtime(request: Request) -> Runtime:
    return request.app.state.runtime


RuntimeDep = Annotated[Runtime, Depends(get_runtime)]


async def get_service(runtime: RuntimeDep) -> GestureService:
    return runtime.service


async def get_store(runtime: RuntimeDep) -> ModelStore:
    return runtime.store


ServiceDep = Annotated[GestureService, Depends(get_service)]
StoreDep = Annotated[ModelStore, Depends(get_store)]

bearer = HTTPBearer(auto_error=False, description="Required when the service is started with GESTURE_API_KEYS.")


async def require_api_key(
    runtime: RuntimeDep, credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(bearer)]
) -> None:
    """Bearer auth when keys are configured; compared in constant time."""
    keys = runtime.settings.api_keys
    if not keys:
        return
    if credentials is None:
        raise Unauthorized("Send the header 'Authorization: Bearer <api key>'.",
                           challenge='Bearer realm="gestures"')
    token = credentials.credentials.encode()
    if not any(hmac.compare_digest(token, key.encode()) for key in keys):
        raise Unauthorized("The API key is not valid; check the token you send.",
                           challenge='Bearer realm="gestures", error="invalid_token"')


Authorized = Depends(require_api_key)


async def api_owner(credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(bearer)],
              runtime: RuntimeDep) -> str:
    """Who owns what this request makes: a digest of its API key (never the key), "" when keys are off."""
    if not runtime.settings.api_keys or credentials is None:
        return ""
    return hashlib.sha256(credentials.credentials.encode()).hexdigest()[:32]


OwnerDep = Annotated[str, Depends(api_owner)]


async def get_jobs(runtime: RuntimeDep) -> JobManager:
    if runtime.jobs is None:
        raise JobsUnavailable("Batch jobs are not available yet (the job store is opening, or could not be "
                            "opened: see the service log); retry shortly.", retry_after=2)
    return runtime.jobs


JobsDep = Annotated[JobManager, Depends(get_jobs)]


class FrameRate(IntEnum):
    """Output rates offered (an IntEnum so query strings like "30" validate and the schema lists them)."""

    FPS_20 = 20
    FPS_30 = 30
    FPS_60 = 60


# The query options of /v1/gestures (and jobs, and live input); each may be given once.
OPTION_NAMES = ("format", "seed", "model", "fps", "rotation", "positions", "robot")


MAX_QUERY_PROBLEMS = 10  # named in a 422; the rest would only make it longer


def query_problems(query: QueryParams, allowed: Sequence[str] = OPTION_NAMES) -> list[dict[str, object]]:
    """Validation errors for options given twice or not known. Query parsing keeps the last of repeated keys
    and drops unknown ones: a client that sent two seeds, or "Format=json", meant something else, so such a
    query is refused, not guessed from."""
    keys = list(dict.fromkeys(query))[:MAX_QUERY_PROBLEMS * 4]  # a query of 7000 keys is not read key by key
    repeated = {key: values for key in keys if len(values := query.getlist(key)) > 1 and key in allowed}
    unknown = [key for key in keys if key not in allowed][:MAX_QUERY_PROBLEMS]
    return [{"loc": ("query", key), "type": "value_error", "input": [shortened(v) for v in values[:4]],
             "msg": f"Give '{key}' once; this request has it {len(values)} times"} for key, values in repeated.items()] + [
            {"loc": ("query", shortened(key)), "type": "extra_forbidden", "input": shortened(query[key]),
             "msg": f"Unknown option '{shortened(key)}'{_did_you_mean(key, allowed)}; the options are {', '.join(allowed)}"}
            for key in unknown] + _unplain_values(query, allowed)


# Numbers are digits alone: int() reads "1_000" and " 5" ("+5" in a query), pydantic "30.0" too, which are more
# likely a client's formatting bug than the number meant. An empty model= is a client's empty variable, not "the
# default". A duration is a plain decimal (float() also reads "1_0" as 10). The range is the route's own check.
PLAIN_NUMBERS = ("seed", "fps", "limit", "offset")
_DIGITS = re.compile(r"[0-9]+")


def _unplain_values(query: QueryParams, allowed: Sequence[str]) -> list[dict[str, object]]:
    problems: list[dict[str, object]] = []
    for key in PLAIN_NUMBERS:
        value = query.get(key)
        if key in allowed and value is not None and value != "" and not _DIGITS.fullmatch(value):
            problems.append({"loc": ("query", key), "type": "int_parsing", "input": shortened(value),
                             "msg": f"Give '{key}' in plain digits (like 42), not '{shortened(value)}'"})
    value = query.get("duration")
    if "duration" in allowed and value is not None and value != "" and not DECIMAL.fullmatch(value):
        problems.append({"loc": ("query", "duration"), "type": "float_parsing", "input": shortened(value),
                         "msg": f"Give 'duration' as a plain decimal number of seconds (like 12.5), not '{shortened(value)}'"})
    if "model" in allowed and query.get("model") == "":
        problems.append({"loc": ("query", "model"), "type": "string_too_short", "input": "",
                         "msg": "'model' is empty; name a bundle (GET /v1/models), or leave model out for the default"})
    return problems


def strict_query(*allowed: str) -> Callable[[Request], None]:
    """A dependency that refuses repeated and unknown query options of a route that takes ``allowed``."""
    def check(request: Request) -> None:
        problems = query_problems(request.query_params, allowed)
        if problems:
            raise RequestValidationError(problems)
    return check


def _did_you_mean(key: str, allowed: Sequence[str]) -> str:
    close = difflib.get_close_matches(key.lower(), allowed, n=1, cutoff=0.6)
    return f" (did you mean '{close[0]}'?)" if close else ""


async def gesture_options(
    request: Request,
    format: Annotated[Format, Query(description="bvh (text/plain), json, jsonl (NDJSON stream) or sse.")] = "bvh",
    seed: Annotated[
        int | None, Query(ge=0, lt=SEED_LIMIT, description="Same seed, same motion; unset = the service picks one.")
    ] = None,
    model: Annotated[str | None, Query(max_length=128, description="Bundle name (GET /v1/models).")] = None,
    fps: Annotated[FrameRate, Query(description="Output frame rate; the model runs at 20.")] = FrameRate.FPS_20,
    rotation: Annotated[Rotation | None, Query(
        description="euler degrees in channel order (the default), expmap, quaternion.")] = None,
    positions: Annotated[bool, Query(description="Add joint positions (cm) to json/jsonl/sse.")] = False,
    robot: Annotated[RobotName | None, Query(
        description="nao or pepper: each frame holds the robot's joint angles (radians) inside its joint and "
                    "speed limits, instead of the skeleton's rotations; json, jsonl and sse only.")] = None,
) -> GestureOptions:
    strict_query(*OPTION_NAMES)(request)
    return GestureOptions(format=format, seed=seed, model=model, fps=int(fps), rotation=rotation or "euler",
                          positions=positions, robot=robot).check(rotation_given=rotation is not None)


OptionsDep = Annotated[GestureOptions, Depends(gesture_options)]


@dataclass(frozen=True)
class Upload:
    audio: bytes
    transcript: bytes | str | None
    ticket: Ticket  # the request's place in the pool, taken before the body was read


def _missing(field: str, msg: str) -> RequestValidationError:
    return RequestValidationError([{"loc": ("body", field), "msg": msg, "type": "missing", "input": None}])


def _unknown(field: str, hint: str) -> RequestValidationError:
    return RequestValidationError([{"loc": ("body", field), "type": "value_error", "input": None,
                                    "msg": f"Unknown part '{field}'. {hint}."}])


def _duplicate(field: str) -> RequestValidationError:
    return RequestValidationError([{"loc": ("body", field), "type": "value_error", "input": None,
                                    "msg": f"Send one '{field}' part; this request has several."}])


def media_type(request: Request) -> str:
    """The request's media type, lower case and without parameters: type and subtype are case-insensitive."""
    return request.headers.get("content-type", "").split(";", 1)[0].strip().lower()


async def read_upload(request: Request, runtime: RuntimeDep) -> Upload:
    """Parse the multipart body (size-limited by the middleware) of a request already admitted.

    AdmissionMiddleware gave the request its place in the pool before the body was read, so at most
    ``workers + queue_size`` bodies are held at once (503 beyond).
    """
    if media_type(request) != "multipart/form-data":
        content_type = request.headers.get("content-type", "")
        raise HTTPException(415, "Send multipart/form-data with an 'audio' file part (and optionally "
                                 f"'transcript'); got {content_type[:100] or 'no content type'}.")
    return await _parse_upload(request, runtime.settings.max_transcript_bytes, request.state.ticket)


async def _parse_upload(request: Request, max_transcript: int, ticket: Ticket) -> Upload:
    content_type = request.headers.get("content-type", "")
    # The loop only gathers the (size- and stall-limited) body; parsing runs in a thread (app.api.multipart).
    body = bytearray()  # one buffer, not a list of chunks and their join: a 46-MB upload is held once
    async for chunk in request.stream():
        body += chunk
    # More parts than the two read are allowed here so that a duplicate or a misnamed part gets its own 422.
    parts = await run_in_threadpool(form_parts, body, content_type, 4, max_transcript)
    for name in ("audio", "transcript"):
        if sum(p.name == name for p in parts) > 1:
            raise _duplicate(name)
    unknown = next((p.name for p in parts if p.name not in ("audio", "transcript")), None)
    if unknown is not None:
        raise _unknown(unknown, "Send 'audio' (a WAV file) and optionally 'transcript'; options such as format "
                                "and seed go in the query string")
    audio = next((p for p in parts if p.name == "audio"), None)
    if audio is None:
        raise _missing("audio", "Field required: a WAV file part named 'audio'")
    if audio.filename is None:
        raise _missing("audio", "'audio' must be a file part (curl -F audio=@speech.wav), not a text field")
    transcript = next((p for p in parts if p.name == "transcript"), None)
    text = transcript_of(transcript, content_type, max_transcript) if transcript is not None else None
    return Upload(audio=bytes(audio.data), transcript=text, ticket=ticket)


def multipart_problem(why: str) -> str:
    """A 400's detail for a body that is not multipart/form-data as clients write it, with what to check."""
    return (f"The multipart body could not be parsed ({why.rstrip('.')}). Send multipart/form-data as curl -F or an "
            "HTTP library writes it: parts separated by the boundary that Content-Type names, each part with a "
            "Content-Disposition header, CRLF line ends, and the closing boundary at the end.")


def form_parts(body: bytes | bytearray, content_type: str, max_parts: int, max_transcript: int) -> list[Part]:
    """A multipart body's parts (blocking: run it in a thread), its failures as the API's problems."""
    try:
        return parse_multipart(body, content_type, max_files=max_parts, max_fields=max_parts,
                               max_field_bytes=max_transcript)
    except FieldTooLarge as exc:
        raise OverLimit(f"The transcript text field is over {max_transcript} bytes; send a shorter transcript "
                        "or raise GESTURE_MAX_TRANSCRIPT_BYTES.", limit=max_transcript) from exc
    except MultipartError as exc:
        if str(exc).startswith("Too many"):  # as a job's 101st audio part is a limit, this is a request's shape
            raise HTTPException(400, f"The request has more than {max_parts} parts; it takes one 'audio' file and at "
                                     "most one 'transcript' (file or text). Send several recordings as a batch job "
                                     "(POST /v1/jobs).") from exc
        raise HTTPException(400, multipart_problem(str(exc))) from exc


def transcript_of(part: Part, content_type: str, max_transcript: int) -> bytes | str:
    """A transcript part's content: a file's bytes (its format is detected), or its text where the part
    declares a charset (curl -F 'transcript=@w.txt;type=text/plain;charset=shift_jis'), or a text field's text."""
    data = bytes(part.data)  # once: a part in several runs is joined on each read of .data
    if part.filename is None and not data.startswith((b"\xff\xfe", b"\xfe\xff", b"\xef\xbb\xbf")):
        return text_of(part, content_type)  # a field with a byte-order mark (curl -F 'transcript=<f') stays bytes
    if len(data) > max_transcript:
        raise transcript_too_large(len(data), max_transcript)
    return as_declared(data, part.content_type)
