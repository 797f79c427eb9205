"""WS /v1/live: audio chunks and words in, frames out as soon as the model can make them (DESIGN 6.2).

The protocol layer only: messages are checked here and handed to :class:`app.inference.live.LiveGenerator`
in a worker thread; frames leave through the same FrameEncoder as the HTTP streams. Every failure ends
the session with an error message and a close code (1008 policy and limits, 1003 bad data, 1011 ours).
"""

from __future__ import annotations

import asyncio
import hmac
import json
import logging
import re
import secrets
import time
from typing import Any, get_args
from urllib.parse import urlsplit

import numpy as np
from fastapi import APIRouter, HTTPException, WebSocket, WebSocketDisconnect
from pydantic import TypeAdapter, ValidationError
from starlette.concurrency import run_in_threadpool

from app.api.deps import FrameRate, Runtime, query_problems
from app.encoding import FrameEncoder, event_json, output_fields
from app.errors import (GestureError, InvalidAudio, InvalidTranscript, OriginNotAllowed, OverLimit, ServiceBusy,
                        Unauthorized, shortened)
from app.inference.live import LiveGenerator
from app.service import SEED_LIMIT, GestureOptions, RobotName, Rotation
from app.speech.audio import MIN_DURATION
from app.speech.timed_words import MAX_WORD_CHARS, RawWord, seconds, word_text
from app.speech.transcripts import END_OVERRUN_TOLERANCE, without_lone_surrogates

log = logging.getLogger("app.live")
router = APIRouter(prefix="/v1", tags=["live"])

POLICY, BAD_DATA, SERVER_FAULT = 1008, 1003, 1011
START_TIMEOUT_SECONDS = 10.0
GIVE_WAY_SECONDS = 1.0  # a starting connection that sent nothing for this long gives way when the places are full
FAIL_TIMEOUT_SECONDS = 2.0  # to say why a session ends, to a client that may not be reading
DRAIN_SECONDS = 0.1  # what a client sends just before an error is read, so the close does not lose the error
# A JSON message sent in a binary frame (audio starting with these bytes is vanishingly unlikely).
CONTROL_AS_BINARY = re.compile(rb'\s*\{\s*"type"\s*:')
FOREVER = 10**9  # FrameEncoder's frame count while the utterance's length is unknown


class BadMessage(GestureError):
    status = 400
    code = "bad-message"
    title = "The message could not be used"


class Idle(GestureError):
    status = 408
    code = "idle"
    title = "The session went quiet"


def close_code(error: GestureError) -> int:
    if error.status >= 500 and not isinstance(error, ServiceBusy):
        return SERVER_FAULT
    if error.status in (401, 403, 404, 408, 413, 429, 503):
        return POLICY
    return BAD_DATA


# The value sets of /v1/gestures's query (app.api.deps.gesture_options), so the two cannot drift apart.
ROTATIONS: tuple[str, ...] = get_args(Rotation)
ROBOTS: tuple[str, ...] = get_args(RobotName)
FRAME_RATES: tuple[int, ...] = tuple(int(rate) for rate in FrameRate)
_BOOLEAN = TypeAdapter(bool)


def options_from_query(query: Any) -> GestureOptions:
    """The query options of /v1/gestures that apply to a live session, checked the same way."""
    def number(name: str, allowed: range | tuple[int, ...]) -> int | None:
        if name not in query:
            return None
        try:
            value = int(query[name])
        except ValueError:
            value = -1
        if value not in allowed:
            raise BadMessage(f"query {name}={query[name][:20]!r} is not valid; use one of {_describe(allowed)}.")
        return value

    problems = query_problems(query)
    if problems:
        raise BadMessage(f"In the query: {problems[0]['msg']}.")
    if query.get("format", "jsonl") != "jsonl":  # accepted for clients that say so; frames are JSON messages
        raise BadMessage(f"query format={query['format'][:20]!r}: live frames are JSON messages; leave format "
                         "out or give jsonl.")
    rotation = query.get("rotation", "euler")
    robot = query.get("robot")
    if robot is not None and robot not in ROBOTS:
        raise BadMessage(f"query robot={robot[:20]!r} is not valid; use one of {', '.join(ROBOTS)}.")
    if rotation not in ROTATIONS:
        raise BadMessage(f"query rotation={rotation[:20]!r} is not valid; use one of {', '.join(ROTATIONS)}.")
    try:  # the words /v1/gestures takes for a boolean (pydantic's: true, 1, yes, on, ...)
        positions = _BOOLEAN.validate_python(query.get("positions", "false"))
    except ValidationError:
        raise BadMessage("query positions must be true or false.") from None
    model = query.get("model")
    if model is not None and len(model) > 128:
        raise BadMessage("query model is longer than 128 characters.")
    return GestureOptions(format="jsonl", seed=number("seed", range(SEED_LIMIT)), model=model,
                          fps=number("fps", FRAME_RATES) or 20, rotation=rotation,  # type: ignore[arg-type]
                          positions=positions, robot=robot,  # type: ignore[arg-type]
                          ).check(rotation_given="rotation" in query)


def _describe(allowed: range | tuple[int, ...]) -> str:
    return f"{allowed.start}..{allowed.stop - 1}" if isinstance(allowed, range) else ", ".join(map(str, allowed))


def check_origin(headers: Any, allowed: list[str]) -> None:
    """Only the service's own pages and GESTURE_CORS_ORIGINS may open a session from a browser.

    Browsers send Origin with every WebSocket but apply no CORS to it, so without this check any site a
    visitor opens could drive the service from their browser. Clients that are not browsers send no Origin.
    """
    origin = headers.get("origin")
    if origin is None or "*" in allowed or origin in allowed:
        return
    if urlsplit(origin).netloc.lower() == headers.get("host", "").lower():  # same origin: the viewer
        return
    raise OriginNotAllowed(f"pages of {shortened(origin, 100)!r} may not open live sessions; add that origin to "
                           "GESTURE_CORS_ORIGINS, or connect from a client that sends no Origin.")


def parse_words(message: dict[str, Any], max_seconds: float, max_words: int, number: int) -> list[RawWord]:
    """A words message's words (the session's ``number``-th), read as an upload's are; a word past the session's
    longest audio is refused (its frames could never come, and the text rows up to it would be made at once)."""
    words = message.get("words")
    if not isinstance(words, list):
        raise InvalidTranscript('a words message holds "words": [{"word", "start", "end"}, ...].')
    if len(words) > max_words:  # before any per-word work, which runs on the event loop
        raise OverLimit(f"a words message holds {len(words)} words, over the {max_words} of a session "
                        "(GESTURE_MAX_WORDS); send the words as they are recognised.", limit=max_words)
    out = []
    for index, item in enumerate(words):
        if not (isinstance(item, dict) and isinstance(item.get("word"), str)
                and all(type(item.get(k)) in (int, float) for k in ("start", "end"))):
            raise InvalidTranscript('each word is {"word": text, "start": seconds, "end": seconds}.')
        where = f"words message {number}, word {index}"
        text = word_text(item["word"], where)
        if len(text) > MAX_WORD_CHARS:  # as uploads refuse it (validate_words), but before the times are read
            raise InvalidTranscript(f'the word "{shortened(text)}" ({where}) is {len(text)} characters long, more than '
                                    f"any word ({MAX_WORD_CHARS}); send one word per entry, not phrases or other text.")
        word = RawWord(text, seconds(item["start"], f"the start of {where}"), seconds(item["end"], f"the end of {where}"),
                       where)
        if word.end > max_seconds + END_OVERRUN_TOLERANCE:
            raise OverLimit(f'the word "{shortened(word.word)}" ends at {word.end:.3g} s, past the {max_seconds:g} s a '
                            "session may last (GESTURE_MAX_AUDIO_SECONDS); send word times in seconds from the "
                            "session's start.", limit=max_seconds)
        out.append(word)
    return out


class LiveSession:
    """One WebSocket session from start message to close."""

    def __init__(self, websocket: WebSocket, runtime: Runtime) -> None:
        self.ws, self.runtime, self.settings = websocket, runtime, runtime.settings
        self.sent = 0  # frames sent
        self.received = 0  # audio bytes received
        self.holds_place = False
        self.stalled = False  # a send timed out: the client is not reading

    async def run(self) -> None:
        await self.ws.accept()
        try:
            await self.serve()
        except WebSocketDisconnect:
            pass  # the client left: nothing more to make
        except GestureError as exc:
            await self.fail(exc)
        except Exception:  # a bug: said to the client, logged, never a silent cut
            log.exception("live session failed")
            await self.fail(GestureError("The server failed during this live session; report the time."))
        finally:
            if self.holds_place:
                self.runtime.live_sessions -= 1
                self.runtime.metrics.live_sessions.dec()

    def take_place(self) -> None:
        """Count the session once it is authenticated: connections that never start cannot fill the places."""
        runtime = self.runtime
        if runtime.live_sessions >= self.settings.max_live_sessions:
            raise ServiceBusy(f"All {self.settings.max_live_sessions} live sessions are in use "
                              "(GESTURE_MAX_LIVE_SESSIONS); retry later.", retry_after=2)
        runtime.live_sessions += 1
        runtime.metrics.live_sessions.inc()
        self.holds_place = True

    async def serve(self) -> None:
        check_origin(self.ws.headers, self.settings.cors_origins)
        options = options_from_query(self.ws.query_params)
        start = await self.start_message()
        if isinstance(start, bytes):
            raise BadMessage('the first message is a text message (JSON), not binary: send {"type": "start", '
                             '"sample_rate", "channels", "encoding"} as text, then the audio as binary messages.')
        if not isinstance(start, dict) or start.get("type") != "start":
            raise BadMessage('the first message is {"type": "start", "sample_rate", "channels", "encoding"}.')
        self.authenticate(start.get("api_key"))
        self.take_place()
        model = self.runtime.store.get(options.model)
        seed = options.seed if options.seed is not None else secrets.randbelow(SEED_LIMIT)
        live = LiveGenerator(model, seed, sample_rate=start.get("sample_rate"), channels=start.get("channels", 1),
                             encoding=start.get("encoding", "pcm_s16le"),
                             max_seconds=self.settings.max_audio_seconds, max_words=self.settings.max_words)
        frames = FrameEncoder(model, FOREVER, options)
        messages = 0  # words messages, to name a word in an error
        # The stream header without duration and frame_count (unknown yet); words arrive as the session goes.
        await self.send_text(event_json({
            "type": "header", "model": {"name": model.name, "version": model.version}, "fps": options.fps,
            "seed": seed, **output_fields(model, options),
            "transcript": {"format": "live", "words": 0, "skipped": []}}))
        began = time.monotonic()
        while True:
            try:
                message = await asyncio.wait_for(self.message(), self.settings.body_timeout_seconds)
            except TimeoutError:
                raise Idle(f"nothing arrived for {self.settings.body_timeout_seconds:g} s "
                           "(GESTURE_BODY_TIMEOUT_SECONDS); send audio, words or end.") from None
            # A session holds a place: one whose audio falls behind real time by the idle timeout (a byte or a
            # words message now and then, to keep it open) is ended, as a stalled upload is.
            behind = time.monotonic() - began - live.seconds
            if behind > self.settings.body_timeout_seconds:
                raise Idle(f"the session's audio is {behind:.0f} s behind real time, more than "
                           f"{self.settings.body_timeout_seconds:g} s (GESTURE_BODY_TIMEOUT_SECONDS); send the audio as "
                           "it is spoken, and end the session between utterances.")
            if isinstance(message, bytes):
                if CONTROL_AS_BINARY.match(message):  # {"type": "end"} sent as binary would play as 15 bytes of audio
                    raise BadMessage("a binary message holds audio samples; send words and end as text messages.")
                self.received += len(message)
                if self.received > self.settings.max_upload_bytes:
                    raise OverLimit(f"The session sent over {self.settings.max_upload_bytes} bytes of audio "
                                    "(GESTURE_MAX_UPLOAD_BYTES, as for uploads); end it and start another.",
                                    limit=self.settings.max_upload_bytes)
                await self.send(frames, await run_in_threadpool(live.add_audio, message))
            elif message.get("type") == "words":
                messages += 1
                live.add_words(parse_words(message, self.settings.max_audio_seconds, self.settings.max_words, messages))
            elif message.get("type") == "end":
                if live.seconds < MIN_DURATION:  # as an upload this short is refused: no motion of made-up frames
                    raise InvalidAudio(f"The session ended after {live.seconds * 1000:.2f} ms of audio; the shortest "
                                       f"the model can use is one frame, {MIN_DURATION * 1000:g} ms. Send the audio "
                                       "before the end message.", reason="too-short")
                poses = await run_in_threadpool(live.finish)
                frames.set_source_frames(live.total_frames or 0, live.seconds)
                await self.send(frames, poses)
                for obj in frames.finish():  # the last pose held to the end of the audio, as offline
                    await self.send_text(event_json(obj))
                    self.sent += 1
                await self.send_text(event_json({"type": "end", "frame_count": self.sent, "words": len(live.words)}))
                try:
                    await asyncio.wait_for(self.ws.close(1000), FAIL_TIMEOUT_SECONDS)
                except TimeoutError:  # every frame went out; a client that stopped reading need not see the close
                    self.stalled = True
                return
            elif message.get("type") == "start":
                raise BadMessage("the session has already started; send audio (binary messages), words or end, "
                                 "and open a new connection for another session.")
            else:
                raise BadMessage(f"unknown message type {str(message.get('type'))[:40]!r}; send words or end.")

    async def start_message(self) -> object:
        """The first message, from a connection not yet authenticated: a server holds up to one WebSocket message
        (16 MiB) for each, so only as many may be starting at once as there are places for two sessions each.
        When they are all taken, one of them may give way to the new connection (:func:`give_way_to`).
        """
        runtime, limit = self.runtime, 2 * max(1, self.settings.max_live_sessions)
        waiting = runtime.live_starting
        counted = not (self.settings.api_keys and self._valid(self._header_token()))  # a key holder is not capped
        if counted and len(waiting) >= limit:
            victim = give_way_to(waiting, limit, time.monotonic())
            if victim is None:
                raise ServiceBusy(f"{limit} live sessions are starting; retry in a moment, and send the start message "
                                  "at once after connecting.", retry_after=2)
            victim.set()
            del waiting[victim]
        give_way = asyncio.Event()
        first = asyncio.ensure_future(self.message())
        displaced = asyncio.ensure_future(give_way.wait())
        try:
            if counted:
                waiting[give_way] = (time.monotonic(), self.ws.client.host if self.ws.client else "")
            done, _ = await asyncio.wait({first, displaced}, timeout=START_TIMEOUT_SECONDS,
                                         return_when=asyncio.FIRST_COMPLETED)
            if first in done:
                return first.result()
            if displaced in done:
                raise ServiceBusy("this connection sent no start message while every starting place was taken, and "
                                  "gave its place to a newer one; send the start message at once after connecting.",
                                  retry_after=1)
            raise Idle(f"no start message within {START_TIMEOUT_SECONDS:g} s; send it at once after connecting, as "
                       'the first message: {"type": "start", "sample_rate": 16000, "channels": 1, '
                       '"encoding": "pcm_s16le"}.')
        finally:
            first.cancel()
            displaced.cancel()
            waiting.pop(give_way, None)

    async def message(self) -> bytes | dict[str, Any]:
        """The next message: binary audio as bytes, text as a JSON object."""
        message = await self.ws.receive()
        if message["type"] == "websocket.disconnect":
            raise WebSocketDisconnect(message.get("code", 1000))
        if message.get("bytes") is not None:
            return message["bytes"]
        text = message.get("text") or ""
        if len(text) > self.settings.max_transcript_bytes:
            raise OverLimit(f"a text message is over {self.settings.max_transcript_bytes} bytes.",
                            limit=self.settings.max_transcript_bytes)
        try:
            parsed = json.loads(text)
        except (ValueError, RecursionError):  # bad syntax, a 5000-digit number, nesting too deep
            raise BadMessage("text messages are JSON objects.") from None
        parsed = without_lone_surrogates(parsed) if "\\u" in text else parsed  # "\\ud800": half an emoji
        if not isinstance(parsed, dict):
            raise BadMessage("text messages are JSON objects.")
        return parsed

    def authenticate(self, api_key: object) -> None:
        if not self.settings.api_keys:
            return
        token = self._header_token() or api_key
        if not isinstance(token, str) or not token:
            raise Unauthorized("Send the header 'Authorization: Bearer <api key>' or \"api_key\" in the start message.")
        if not self._valid(token):
            raise Unauthorized("The API key is not valid; check the key you send.")

    def _header_token(self) -> str | None:
        header = self.ws.headers.get("authorization", "")
        return header[7:].strip() if header.lower().startswith("bearer ") else None

    def _valid(self, token: str | None) -> bool:
        return bool(token) and any(hmac.compare_digest(token.encode(), key.encode()) for key in self.settings.api_keys)

    async def send(self, frames: FrameEncoder, poses: np.ndarray) -> None:
        if len(poses):
            for obj in frames.push(poses):
                await self.send_text(event_json(obj))
                self.sent += 1

    async def send_text(self, text: str) -> None:
        """One message; a client that reads nothing for the idle timeout loses its session (and its place)."""
        timeout = self.settings.body_timeout_seconds
        try:
            await asyncio.wait_for(self.ws.send_text(text), timeout)
        except TimeoutError:
            self.stalled = True
            raise Idle(f"the client read nothing for {timeout:g} s (GESTURE_BODY_TIMEOUT_SECONDS); read the frames "
                       "as they come.") from None

    async def fail(self, error: GestureError) -> None:
        if self.stalled:  # it reads nothing, so nothing more is sent; the server closes the transport after us
            return
        try:
            if not await self._drained():
                return  # the client is gone
            await asyncio.wait_for(self.ws.send_text(json.dumps({"type": "error", "status": error.status,
                                                                  "code": error.code, "detail": error.detail})),
                                   FAIL_TIMEOUT_SECONDS)
            await asyncio.wait_for(self.ws.close(close_code(error), reason=error.code), FAIL_TIMEOUT_SECONDS)
        except (TimeoutError, WebSocketDisconnect, RuntimeError):  # not reading, already gone or closed
            pass

    async def _drained(self) -> bool:
        """Read what the client sent before it could know of the error (its start message, when the query was
        refused on connecting): closing with it unread resets the connection, and the error message is lost.
        False if the client left."""
        deadline = time.monotonic() + DRAIN_SECONDS
        while (left := deadline - time.monotonic()) > 0:
            try:
                message = await asyncio.wait_for(self.ws.receive(), left)
            except TimeoutError:
                return True
            if message["type"] == "websocket.disconnect":
                return False
        return True


def give_way_to(waiting: dict[asyncio.Event, tuple[float, str]], limit: int, now: float) -> asyncio.Event | None:
    """Which starting connection gives way to a new one when all ``limit`` places are taken (None: refuse it).

    The oldest connection of a client address that holds more than half the places, however young: one
    address cannot keep the others out, however fast it connects. Else the oldest of all, once it has sent
    nothing for GIVE_WAY_SECONDS: clients send the start message at once, so a connection that has not is
    one that never will. A burst of real clients from several addresses is not cut. Not a cap per address: a
    backend that opens sessions for many agents, or a proxy, is one address, and starts as many as it likes.
    """
    by_address: dict[str, list[asyncio.Event]] = {}
    for event, (_, address) in waiting.items():  # oldest first
        by_address.setdefault(address, []).append(event)
    heaviest = max(by_address.values(), key=len)
    if len(heaviest) > limit // 2:
        return heaviest[0]
    oldest, (since, _) = next(iter(waiting.items()))
    return oldest if now - since >= GIVE_WAY_SECONDS else None


@router.websocket("/live")
async def live(websocket: WebSocket) -> None:
    """Live input (DESIGN 6.2); see the README's "Live input"."""
    await LiveSession(websocket, websocket.app.state.runtime).run()


@router.get("/live", include_in_schema=False)
async def live_over_http() -> None:
    """A plain HTTP request to the WebSocket endpoint: 426, saying what it takes (RFC 9110 §15.5.22)."""
    raise HTTPException(426, "/v1/live is a WebSocket endpoint: open it with a WebSocket client "
                             "(ws://HOST/v1/live, or python -m app.client live speech.wav), not a plain HTTP request.",
                        headers={"Upgrade": "websocket", "Connection": "Upgrade"})
