"""Pipeline glue without FastAPI: upload bytes → audio, transcript, speech features → frames → encoded output.

The routers in app/api only parse the request and call :class:`GestureService`; everything that decides
what is generated (limits, model choice, seeds, encoding) lives here so it can be tested without HTTP and
reused by batch jobs.
"""

from __future__ import annotations

import logging
import secrets
import threading
from collections.abc import AsyncIterator, Callable, Iterator
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from app.encoding import FrameEncoder, bvh_text, dumps, ndjson_line, output_count, output_fields, sse_event
from app.errors import Cancelled, GestureError, InvalidOptions
from app.inference.generator import GestureModel
from app.inference.store import ModelStore
from app.pool import InferencePool, Ticket
from app.speech.audio import decode_wav
from app.speech.transcripts import Transcript, parse_transcript

log = logging.getLogger("app.service")

Format = Literal["bvh", "json", "jsonl", "sse"]
Rotation = Literal["euler", "expmap", "quaternion"]
RobotName = Literal["nao", "pepper"]
MEDIA_TYPES: dict[str, str] = {
    "bvh": "text/plain; charset=utf-8",  # BVH is text; model/bvh is not a registered type
    "json": "application/json",
    "jsonl": "application/x-ndjson",
    "sse": "text/event-stream",
}
SEED_LIMIT = 2**32  # seeds are uint32 so every client language can hold them


@dataclass(frozen=True)
class GestureOptions:
    """What the client asked for (query parameters of POST /v1/gestures)."""

    format: Format = "bvh"
    seed: int | None = None
    model: str | None = None
    fps: int = 20
    rotation: Rotation = "euler"
    positions: bool = False
    robot: RobotName | None = None  # frames become the robot's joint angles (app.motion.robots)

    def check(self, rotation_given: bool = False) -> GestureOptions:
        """Raise InvalidOptions where two options cannot both hold; say which to drop."""
        if self.robot is None:
            if self.format == "bvh" and (self.rotation != "euler" or self.positions):
                # A BVH holds Euler angles in each joint's channel order; silently ignoring the option would not do.
                given = f"rotation={self.rotation}" if self.rotation != "euler" else "positions=true"
                raise InvalidOptions(f"{given} shapes the frames of format=json, jsonl and sse; a BVH always holds "
                                     "Euler angles in each joint's channel order. Leave it out, or ask for json.")
            return self
        if self.format == "bvh":
            raise InvalidOptions(f"robot={self.robot} gives the robot's joint angles, which a BVH cannot hold; "
                                 "ask for format=json, jsonl or sse, or leave robot out for the skeleton's BVH.")
        if self.positions:
            raise InvalidOptions(f"positions are the skeleton's joint positions; with robot={self.robot} each frame "
                                 "holds the robot's joint angles. Leave out positions=true or robot.")
        if rotation_given:
            raise InvalidOptions(f"with robot={self.robot} each frame holds one angle in radians per robot joint; "
                                 "rotation applies to the skeleton only. Leave out rotation or robot.")
        return self


@dataclass(frozen=True)
class Limits:
    """Per-request limits a deployment may change (settings)."""

    max_audio_seconds: float = 300.0
    max_words: int = 5000


@dataclass
class Prepared:
    """Everything decided before the first frame: model, features, seed, output frame count."""

    model: GestureModel
    speech: Any  # app.inference.features.SpeechFeatures
    seed: int
    duration: float
    transcript: Transcript | None
    options: GestureOptions

    @property
    def out_frames(self) -> int:
        return output_count(self.speech.frames, self.model.fps, self.options.fps, self.speech.duration)

    def headers(self) -> dict[str, str]:
        """Response headers that report what the service chose (seed, model, transcript)."""
        return {
            "X-Gesture-Seed": str(self.seed),
            "X-Gesture-Model": f"{self.model.name}/{self.model.version}",
            "X-Gesture-Transcript": self.transcript.format if self.transcript else "none",
            "X-Gesture-Frames": str(self.out_frames),
            "X-Gesture-FPS": str(self.options.fps),
        }

    def describe(self) -> dict[str, Any]:
        """Header fields shared by the JSON body and the stream's header object."""
        words = len(self.transcript.words) if self.transcript else 0
        return {
            "model": {"name": self.model.name, "version": self.model.version},
            "fps": self.options.fps,
            "seed": self.seed,
            "duration": self.duration,
            "frame_count": self.out_frames,
            **output_fields(self.model, self.options),
            "transcript": {
                "format": self.transcript.format if self.transcript else None,
                "words": words,
                "skipped": list(self.transcript.skipped) if self.transcript else [],
            },
        }


@dataclass
class Rendered:
    """A response the router sends as is: whole body or async chunks, with media type and headers."""

    media_type: str
    headers: dict[str, str]
    body: bytes | None = None
    chunks: AsyncIterator[bytes] | None = None
    transcript: dict[str, Any] | None = None  # what was read from it: format, words, skipped (describe())


@dataclass
class GestureService:
    """POST /v1/gestures without HTTP: admits work into the pool, runs the pipeline, encodes."""

    store: ModelStore
    pool: InferencePool
    limits: Limits = field(default_factory=Limits)
    on_frames: Callable[[str, int], None] = lambda model, n: None  # metrics hook
    # Work outside the pool that also needs the cores now (open live sessions): a request is then not alone.
    busy_elsewhere: Callable[[], bool] = lambda: False
    _generating: int = field(default=0, init=False)
    _lock: threading.Lock = field(default_factory=threading.Lock, init=False)

    def prepare(self, audio: bytes, transcript: bytes | str | None, options: GestureOptions) -> Prepared:
        """Validate and featurise (blocking): decode the WAV, parse the words, build generator inputs."""
        model = self.store.get(options.model)
        decoded = decode_wav(audio, max_duration=self.limits.max_audio_seconds)
        parsed: Transcript | None = None
        if transcript is not None:  # an empty one parses to no words: every frame gets the silence vector
            parsed = parse_transcript(transcript, duration=decoded.duration, max_words=self.limits.max_words)
        speech = model.speech_features(decoded, parsed)
        seed = options.seed if options.seed is not None else secrets.randbelow(SEED_LIMIT)
        return Prepared(model, speech, seed, decoded.duration, parsed, options)

    def frames(self, prepared: Prepared, should_stop: Callable[[], bool] = lambda: False) -> Iterator[np.ndarray]:
        """The model's 20 FPS expmap frames in small blocks (n, pose_dim) as they are produced, counted for metrics."""
        n = 0
        with self._lock:
            self._generating += 1
        try:
            for block in prepared.model.generate(prepared.speech, prepared.seed, alone=self._alone):
                if should_stop():
                    break
                n += len(block)
                yield block
        finally:
            with self._lock:
                self._generating -= 1
            self.on_frames(prepared.model.name, n)

    def _alone(self) -> bool:
        """No other generation (request or job item) in progress, no request waiting and no live session: use
        every core."""
        return self._generating <= 1 and self.pool.admitted <= 1 and not self.busy_elsewhere()

    def _events(self, audio: bytes, transcript: bytes | str | None, options: GestureOptions,
                should_stop: Callable[[], bool]) -> Iterator[dict[str, Any] | list[dict[str, Any]]]:
        """The stream's objects: the header (with the response headers), then lists of frames as each
        block of the rollout completes them, then ``[end]``."""
        prepared = self.prepare(audio, transcript, options)
        yield {"type": "header", **prepared.describe(), "headers": prepared.headers()}
        encoder = FrameEncoder(prepared.model, prepared.speech.frames, options, prepared.speech.duration)
        sent = 0
        for block in self.frames(prepared, should_stop):
            objs = encoder.push(block)
            sent += len(objs)
            if objs:
                yield objs
        if should_stop():
            return
        objs = encoder.finish()
        sent += len(objs)
        yield [*objs, {"type": "end", "frame_count": sent}]

    def render_now(self, audio: bytes, transcript: bytes | str | None, options: GestureOptions,
                   should_stop: Callable[[], bool] = lambda: False) -> Rendered:
        """Any format as one body, blocking: what POST /v1/gestures sends, byte for byte, and a job item keeps.

        Raises :class:`Cancelled` when ``should_stop`` turns true, so a cut-short motion is never returned.
        """
        if options.format in ("jsonl", "sse"):
            encode = event_encoder(options.format)
            events = self._events(audio, transcript, options, should_stop)
            header = next(events)
            headers = header.pop("headers")
            body = b"".join([encode(header), *(encode(obj) for batch in events for obj in batch)])
            if should_stop():
                raise Cancelled("The request was cancelled before its motion was complete.")
            return Rendered(MEDIA_TYPES[options.format], headers, body=body, transcript=header["transcript"])
        prepared = self.prepare(audio, transcript, options)
        if should_stop():
            raise Cancelled("The request was cancelled before generation started.")
        blocks = list(self.frames(prepared, should_stop))
        if should_stop():
            raise Cancelled("The request was cancelled before its motion was complete.")
        features = np.concatenate(blocks) if blocks else np.empty((0, prepared.model.pose_dim))
        headers, described = prepared.headers(), prepared.describe()
        if options.format == "bvh":
            body = bvh_text(prepared.model, features, options.fps, prepared.speech.duration).encode()
            headers["Content-Disposition"] = 'attachment; filename="gestures.bvh"'
        else:
            encoder = FrameEncoder(prepared.model, prepared.speech.frames, options, prepared.speech.duration)
            encoded = encoder.encode_all(features)
            values = "angles" if options.robot else "rotations"
            doc = described | {"frames": [f[values] for f in encoded]}
            if options.positions:
                doc["positions"] = [f["positions"] for f in encoded]
            body = dumps(doc).encode()
        return Rendered(MEDIA_TYPES[options.format], headers, body=body, transcript=described["transcript"])

    async def render(self, audio: bytes, transcript: bytes | str | None, options: GestureOptions,
                     should_stop: Callable[[], bool] = lambda: False, ticket: Ticket | None = None) -> Rendered:
        """bvh / json: the whole motion, computed in the pool (stopped early when ``should_stop`` turns true)."""
        return await self.pool.run(self.render_now, audio, transcript, options, should_stop, ticket=ticket)

    async def stream(self, audio: bytes, transcript: bytes | str | None, options: GestureOptions,
                     ticket: Ticket | None = None) -> Rendered:
        """jsonl / sse: errors before the first byte become problems; then the frames, in chunks as they are made."""
        encode = event_encoder(options.format)

        def produce(should_stop: Callable[[], bool]) -> Iterator[dict[str, Any] | bytes]:
            """The header as a dict (its headers go on the response), then each block's objects encoded."""
            events = self._events(audio, transcript, options, should_stop)
            yield next(events)  # type: ignore[misc]
            for batch in events:  # encoded in the worker, off the event loop
                yield b"".join(map(encode, batch))  # type: ignore[arg-type]

        batches = self.pool.iterate(produce, ticket=ticket)
        first = await anext(batches)  # raises the pipeline's error before the response starts
        header = first[0]
        assert isinstance(header, dict)
        headers = header.pop("headers")

        async def chunks() -> AsyncIterator[bytes]:
            try:
                yield encode(header) + b"".join(first[1:])  # type: ignore[arg-type]
                async for batch in batches:
                    yield b"".join(batch)  # type: ignore[arg-type]
            except GestureError as exc:  # after the header a problem can only be reported in-stream
                yield encode({"type": "error", "status": exc.status, "code": exc.code, "detail": exc.detail})
            except Exception:  # a bug mid-stream: said in the stream, never a silently cut connection
                log.exception("stream failed after its header")
                yield encode({"type": "error", "status": 500, "code": "internal-error",
                              "detail": "The server failed while generating this stream; report the request id."})
            finally:
                await batches.aclose()

        headers["Cache-Control"] = "no-cache"
        headers["X-Accel-Buffering"] = "no"  # nginx: do not buffer the stream
        return Rendered(MEDIA_TYPES[options.format], headers, chunks=chunks())


def event_encoder(format: str) -> Callable[[dict[str, Any]], bytes]:
    """One stream object → its bytes: an SSE event, or one NDJSON line."""
    return sse_event if format == "sse" else ndjson_line


__all__ = [
    "GestureOptions",
    "GestureService",
    "Limits",
    "MEDIA_TYPES",
    "Prepared",
    "Rendered",
    "event_encoder",
]
