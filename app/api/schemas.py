"""Response models: they validate what the JSON routes return and document it in openapi.json."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from app.api.problems import PROBLEM_MEDIA_TYPE


class Problem(BaseModel):
    """RFC 9457 problem details (extension members such as ``limit`` or ``errors`` may be present)."""

    model_config = ConfigDict(extra="allow")

    type: str = Field(examples=["tag:speech-gesture-gan,2024:problem:invalid-audio"])
    title: str
    status: int
    detail: str = Field(description="What went wrong and what to change.")
    code: str = Field(description="Machine-readable error code (stable).")
    request_id: str | None = None


class ModelRef(BaseModel):
    name: str
    version: str


class TranscriptInfo(BaseModel):
    format: str | None = Field(description="Detected transcript format; null when none was sent (silence).")
    words: int
    skipped: list[str] = Field(description="Notes on words that could not be used (e.g. not aligned).")


class TranscriptWord(BaseModel):
    word: str
    start: float = Field(description="Seconds from the start of the audio.")
    end: float


class TranscriptWords(BaseModel):
    """What POST /v1/transcripts read: the format it detected and the words, sorted by start."""

    format: str
    words: list[TranscriptWord]
    skipped: list[str] = Field(description="Notes on words that could not be used (e.g. not aligned).")


class RobotInfo(BaseModel):
    """With robot=nao|pepper: the robot's joints and the limits every angle was kept inside."""

    name: Literal["nao", "pepper"]
    joints: list[str]
    limits: dict[str, list[float]] = Field(description="Per joint, [lower, upper] in radians.")
    speed_limits: dict[str, float] = Field(description="Per joint, the largest speed used, radians per second.")
    units: str
    source: str = Field(description="Where the limits come from (Aldebaran's joint tables).")
    head_pitch_by_yaw: list[list[float]] | None = Field(
        None, description="NAO: rows of [head yaw, min head pitch, max head pitch], radians; interpolated linearly.")


class GestureMotion(BaseModel):
    """The JSON body of POST /v1/gestures?format=json."""

    model: ModelRef
    fps: int
    seed: int
    duration: float = Field(description="Seconds of the uploaded audio.")
    frame_count: int
    joints: list[str] = Field(description="The skeleton's driven joints, or with robot the robot's joints.")
    rotation: Literal["euler", "expmap", "quaternion", "angle"] = Field(
        description="What a frame holds per joint; 'angle' (one joint angle in radians) with robot.")
    robot: RobotInfo | None = None
    transcript: TranscriptInfo
    frames: list[list[float]] = Field(
        description="Per frame, the joints' rotations in joint order: 3 values a joint (euler degrees in the "
        "skeleton's channel order, or expmap radians) or 4 (quaternion w, x, y, z); with robot, one angle in "
        "radians per robot joint."
    )
    positions: list[list[list[float]]] | None = Field(
        None, description="With positions=true: per frame, per joint, [x, y, z] in cm, hip-centred."
    )


class ModelSummary(BaseModel):
    model_config = ConfigDict(extra="allow")

    name: str
    state: Literal["loading", "ready", "failed"]
    version: str | None = None
    fps: int | None = None
    joints: list[str] | None = None
    text_encoder: str | None = None
    error: str | None = Field(None, description="Why the bundle is not served.")


class ModelList(BaseModel):
    default: str | None
    models: list[ModelSummary]


class ModelDetail(ModelSummary):
    manifest: dict[str, Any] | None = Field(None, description="The bundle's manifest.json (when it loaded).")


class Liveness(BaseModel):
    status: Literal["live"] = "live"


class Readiness(BaseModel):
    status: Literal["ready"] = "ready"
    detail: str
    default_model: str | None
    models: list[ModelSummary]
    workers: int
    capacity: int = Field(description="Requests admitted at once (running + queued).")
    admitted: int


class OipLive(BaseModel):
    live: bool


class OipReady(BaseModel):
    ready: bool


class OipModelReady(BaseModel):
    name: str
    ready: bool


class OipServerMetadata(BaseModel):
    name: str
    version: str
    extensions: list[str] = Field(description="None: inference is POST /v1/gestures, whose inputs are files.")


class OipTensor(BaseModel):
    name: str
    datatype: str
    shape: list[int]


class OipModelMetadata(BaseModel):
    name: str
    versions: list[str]
    platform: str
    inputs: list[OipTensor] = Field(description="What POST /v1/gestures takes: a WAV and a transcript, as bytes.")
    outputs: list[OipTensor] = Field(description="The poses it makes: one row of expmap values per frame.")


JobStatus = Literal["queued", "running", "succeeded", "failed", "cancelled"]


class JobItemView(BaseModel):
    name: str = Field(description="The audio part's file stem; transcripts pair with it by the same stem.")
    status: JobStatus
    duration: float = Field(description="Seconds of audio.")
    transcript: bool = Field(description="False: no transcript was sent; the item runs on the silence vector.")
    seed: int
    attempts: int = Field(description="Times a worker took the item up (more than 1 after a worker was lost).")
    started: float | None = None
    finished: float | None = None
    error: dict[str, Any] | None = Field(None, description="Why the item failed: status, code, title, detail.")
    result: str | None = Field(None, description="URL of the result once the item has succeeded.")
    note: str | None = Field(None, description="What the service assumed, e.g. no transcript (silence vector).")
    transcript_read: TranscriptInfo | None = Field(
        None, description="Once the item has succeeded: what was read from its transcript (format, words, notes on "
                          "what was skipped), as in the body of /v1/gestures.")


class JobView(BaseModel):
    """A batch job: its items, their states and results (times are Unix seconds)."""

    id: str
    status: JobStatus = Field(description="cancelled once asked; failed if any item failed; else from the items.")
    created: float
    started: float | None = None
    finished: float | None = None
    options: dict[str, Any] = Field(description="The query options of the submission (as for /v1/gestures).")
    counts: dict[str, int] = Field(description="Items by status.")
    items: list[JobItemView]
    links: dict[str, str]


class JobList(BaseModel):
    jobs: list[JobView]
    total: int = Field(description="Jobs of this key that match the filter.")
    limit: int
    offset: int
    next: str | None = Field(description="URL of the next page, or null.")


def multipart_body(properties: dict[str, Any], required: list[str]) -> dict[str, Any]:
    """An OpenAPI requestBody of multipart/form-data with these parts (routers parse the form themselves)."""
    schema = {"type": "object", "required": required, "properties": properties}
    return {"required": True, "content": {"multipart/form-data": {
        "schema": schema, "encoding": {"audio": {"contentType": "audio/wav, audio/x-wav, application/octet-stream"}}}}}


def problem_responses(*statuses: int) -> dict[int | str, dict[str, Any]]:
    """OpenAPI ``responses`` entries for error statuses, all application/problem+json."""
    text = {
        400: "The request body could not be parsed.",
        401: "Missing or wrong Bearer token.",
        404: "No such model or job.",
        406: "The Accept header excludes the media type of the requested format.",
        408: "The request body stalled or arrived too slowly (GESTURE_BODY_TIMEOUT_SECONDS).",
        409: "The resource's state does not allow it (a job already finished, a key still being accepted).",
        413: "Upload, audio duration or word count over a limit.",
        415: "The body is not of a media type the route takes (uploads: multipart/form-data), or is compressed.",
        422: "Invalid parameters, audio or transcript.",
        503: "Busy (queue full) or the model is not ready; see Retry-After.",
    }
    return {
        status: {"description": text.get(status, "Error."),
                 "content": {PROBLEM_MEDIA_TYPE: {"schema": {"$ref": "#/components/schemas/Problem"}}}}
        for status in statuses
    }
