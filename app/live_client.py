"""`python -m app.client live speech.wav [--transcript words.json]`: a WAV through WS /v1/live in real time.

It plays the part of a TTS or a microphone: the audio goes out in chunks (100 ms by default) at the pace
it would be spoken, each word 0.3 s after it ends (as an ASR would emit it), and every frame that comes
back is timed against the moment of speech it belongs to. Prints the seed and the latency it measured;
``-o`` keeps the session as JSON lines (header, frames, end). From Python: :func:`stream_live`.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from urllib.parse import urlencode

import soundfile as sf
from websockets.exceptions import ConnectionClosed, InvalidHandshake, InvalidStatus, InvalidURI
from websockets.sync.client import connect

from app.client import (
    API_KEY_HELP, INTERRUPTED, KEY_HINT, default_api_key, default_url, missing_input, unwritable, url_problem,
)
from app.errors import GestureError


@dataclass
class LiveResult:
    """What a session gave back: the header, the frames, the end (or error) message and each frame's delay."""

    header: dict[str, Any] = field(default_factory=dict)
    frames: list[dict[str, Any]] = field(default_factory=list)
    last: dict[str, Any] = field(default_factory=dict)
    latencies: list[float] = field(default_factory=list)  # seconds from the moment of speech to arrival
    close_code: int | None = None

    def summary(self) -> str:
        if not self.latencies:
            return f"{len(self.frames)} frames, {self.last.get('type')}"
        ordered = sorted(self.latencies)
        p95 = ordered[min(len(ordered) - 1, int(0.95 * len(ordered)))]
        return (f"{len(self.frames)} frames; latency median {statistics.median(ordered):.3f} s, p95 {p95:.3f} s, "
                f"max {ordered[-1]:.3f} s")


def read_words(path: Path | None, duration: float) -> list[dict[str, Any]]:
    """Any transcript format the service reads, as the live protocol's word objects."""
    if path is None:
        return []
    from app.speech.transcripts import parse_transcript

    transcript = parse_transcript(path.read_bytes(), duration=duration)
    return [{"word": w.word, "start": w.start, "end": w.end} for w in transcript.words]


def stream_live(url: str, audio: Path, transcript: Path | None = None, *, api_key: str | None = None,
                chunk_seconds: float = 0.1, word_delay: float = 0.3, realtime: bool = True,
                words_first: bool = False, **params: Any) -> LiveResult:
    """Send ``audio`` (a WAV) as a live session and collect what comes back.

    ``realtime`` paces the chunks at speaking speed; without it they go as fast as the server makes frames,
    at most AHEAD_SECONDS of audio ahead of the last frame back (a client far ahead of the server fills the
    connection until the server's keepalive pings go unanswered behind the audio, and it closes). ``words_first``
    sends every word before any audio (a TTS knows its text), otherwise each goes ``word_delay`` after its end.
    ``params``: seed, model, fps, rotation, positions, robot.
    """
    pcm, rate = sf.read(str(audio), dtype="int16", always_2d=True)
    duration = len(pcm) / rate
    words = read_words(transcript, duration)
    query = urlencode({k: str(v).lower() if isinstance(v, bool) else v for k, v in params.items() if v is not None})
    ws_url = url.replace("http://", "ws://").replace("https://", "wss://").rstrip("/") + "/v1/live" + \
        (f"?{query}" if query else "")
    headers = {"Authorization": f"Bearer {api_key}"} if api_key else None
    result = LiveResult()
    step = max(1, int(rate * chunk_seconds))
    made = threading.Condition()  # the receiver tells the sender each frame's time (result.frames grows)
    with connect(ws_url, additional_headers=headers, max_size=None, open_timeout=30) as ws:
        ws.send(json.dumps({"type": "start", "sample_rate": rate, "channels": pcm.shape[1], "encoding": "pcm_s16le"}))
        started = time.perf_counter()

        def send() -> None:
            try:
                send_all()
            except ConnectionClosed:  # the server ended the session; the receiver reports why
                pass

        def send_all() -> None:
            pending = list(words)
            if words_first and pending:
                ws.send(json.dumps({"type": "words", "words": pending}))
                pending = []
            for first in range(0, len(pcm), step):
                end = min(len(pcm), first + step)
                if realtime:  # the audio up to `end` exists only at that moment of speech
                    time.sleep(max(0.0, started + end / rate - time.perf_counter()))
                else:  # no further ahead of the server than AHEAD_SECONDS
                    with made:
                        made.wait_for(lambda: end / rate - _last_time(result) <= AHEAD_SECONDS or ws.close_code is not None,
                                      timeout=60)
                ws.send(pcm[first:end].astype("<i2").tobytes())
                heard = end / rate
                due = [w for w in pending if w["end"] + word_delay <= heard]
                if due:
                    ws.send(json.dumps({"type": "words", "words": due}))
                    pending = [w for w in pending if w not in due]
            if pending:
                ws.send(json.dumps({"type": "words", "words": pending}))
            ws.send(json.dumps({"type": "end"}))

        sender = threading.Thread(target=send, name="live-sender", daemon=True)
        sender.start()
        try:
            for raw in ws:
                message = json.loads(raw)
                kind = message.get("type")
                if kind == "header":
                    result.header = message
                elif kind == "frame":
                    with made:
                        result.frames.append(message)
                        made.notify()
                    if realtime:
                        result.latencies.append(time.perf_counter() - started - message["time"])
                else:
                    result.last = message
        except ConnectionClosed:
            pass
        with made:
            made.notify()  # a sender waiting for frames that will not come
        result.close_code = ws.close_code
        sender.join(5)
    return result


AHEAD_SECONDS = 5.0  # audio a fast client sends beyond the last frame it has back (the look-ahead is 1 s)


def _last_time(result: LiveResult) -> float:
    return result.frames[-1]["time"] if result.frames else 0.0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m app.client live", description=__doc__.splitlines()[0])
    parser.add_argument("audio", type=Path, help="WAV file, sent as pcm_s16le at its own rate and channels")
    parser.add_argument("--transcript", type=Path, help="words with times, any format the service reads")
    parser.add_argument("--url", default=default_url(), help="service base URL (default: $GESTURE_URL or "
                        "http://127.0.0.1:8000)")
    parser.add_argument("--api-key", default=default_api_key(), help=API_KEY_HELP)
    parser.add_argument("--chunk-ms", type=float, default=100.0, help="audio per message (default 100 ms)")
    parser.add_argument("--word-delay", type=float, default=0.3, help="seconds after a word ends that it is sent")
    parser.add_argument("--words-first", action="store_true",
                        help="send every word before the audio, as a TTS that knows its text would")
    parser.add_argument("--fast", action="store_true", help="send as fast as possible (no latency figures)")
    parser.add_argument("-o", "--output", type=Path,
                        help="write the session as JSON lines: header, frames, end (when it ends well)")
    parser.add_argument("--seed", type=int)
    parser.add_argument("--model")
    parser.add_argument("--fps", type=int, choices=[20, 30, 60])
    parser.add_argument("--rotation", choices=["euler", "expmap", "quaternion"])
    parser.add_argument("--positions", action="store_true", help="joint positions (cm) in each frame too")
    parser.add_argument("--robot", choices=["nao", "pepper"], help="the robot's joint angles instead of the skeleton")
    args = parser.parse_args(argv)
    if (problem := url_problem(args.url) or missing_input(args.audio, args.transcript) or unwritable(args.output)):
        print(f"error: {problem}", file=sys.stderr)
        return 2
    try:
        result = stream_live(args.url, args.audio, args.transcript, api_key=args.api_key,
                             chunk_seconds=args.chunk_ms / 1000, word_delay=args.word_delay, realtime=not args.fast,
                             words_first=args.words_first,
                             seed=args.seed, model=args.model, fps=args.fps, rotation=args.rotation,
                             positions=args.positions or None, robot=args.robot)
    except InvalidStatus as exc:  # refused before the session: a wrong path, a proxy, a key
        status = exc.response.status_code
        hint = ("; give the service's base URL, like http://127.0.0.1:8000" if status in (403, 404) else
                KEY_HINT if status == 401 else "")
        print(f"error: the service refused the WebSocket at {args.url} (HTTP {status}){hint}", file=sys.stderr)
        return 1
    except (OSError, ConnectionClosed, InvalidURI, InvalidHandshake) as exc:
        print(f"error: cannot reach {args.url}: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted: nothing was written", file=sys.stderr)
        return INTERRUPTED
    except sf.SoundFileError as exc:  # read here, before sending: the service reads more WAV layouts
        print(f"error: cannot read {args.audio} as audio ({exc}); convert it, e.g. `ffmpeg -i {args.audio} "
              "-c:a pcm_s16le out.wav`", file=sys.stderr)
        return 2
    except GestureError as exc:  # the transcript, read here to send its words as they are spoken
        print(f"error: {args.transcript}: {exc.detail}", file=sys.stderr)
        return 2
    if args.output and result.last.get("type") == "end":  # a failed session leaves an existing file as it was
        lines = [result.header, *result.frames, result.last]
        partial = args.output.with_name(f".{args.output.name}.partial")
        partial.write_text("".join(json.dumps(m) + "\n" for m in lines), encoding="utf-8")
        os.replace(partial, args.output)
    if result.last.get("type") == "error":
        print(f"error: {result.last.get('status')} {result.last.get('detail')}", file=sys.stderr)
        return 1
    if result.last.get("type") != "end":  # closed by the server or the network without a word
        print(f"error: the session ended after {len(result.frames)} frames without its end message (close code "
              f"{result.close_code})", file=sys.stderr)
        return 1
    print(f"seed {result.header.get('seed')}, model {result.header.get('model', {}).get('name')}; {result.summary()}",
          file=sys.stderr)
    return 0


__all__ = ["LiveResult", "stream_live"]

if __name__ == "__main__":
    raise SystemExit(main())
