"""A small client for the gesture service (copy it into your virtual agent; it needs only httpx).

    python -m app.client speech.wav --transcript words.tsv -o out.bvh
    python -m app.client speech.wav --format jsonl --fps 30 --seed 7 -o frames.jsonl
    python -m app.client speech.wav --robot nao --naoqi play.py --ros trajectory.json  # robot joint angles
    python -m app.client batch corpus/ --out motion/         # a folder through /v1/jobs, resumable
    python -m app.client live speech.wav --transcript w.json  # WS /v1/live in real time, latency printed

From Python::

    with GestureClient("http://127.0.0.1:8000") as client:
        bvh = client.gestures_bvh(Path("speech.wav"), transcript=Path("words.tsv"), seed=7)
        for event in client.stream(Path("speech.wav")):   # header, frames as generated, end
            ...
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx


def default_url() -> str:
    """Where the command-line clients go unless told: $GESTURE_URL, else the local default."""
    return os.environ.get("GESTURE_URL", "http://127.0.0.1:8000")


def default_api_key() -> str | None:
    """The key the command-line clients send unless told: $GESTURE_API_KEY (kept out of the shell history)."""
    return os.environ.get("GESTURE_API_KEY") or None


API_KEY_HELP = "Bearer token when the service requires one (default: $GESTURE_API_KEY)"


class GestureServiceError(Exception):
    """An error response from the service (its RFC 9457 problem document is in ``problem``)."""

    def __init__(self, status: int, problem: dict[str, Any]) -> None:
        super().__init__(f"{status} {problem.get('title', '')}: {problem.get('detail', '')}".strip())
        self.status = status
        self.problem = problem


class GestureClient:
    """Thin httpx wrapper: one method per use, errors raised as :class:`GestureServiceError`."""

    def __init__(self, base_url: str = "http://127.0.0.1:8000", *, api_key: str | None = None,
                 timeout: float = 120.0) -> None:
        headers = {"Authorization": f"Bearer {api_key}"} if api_key else {}
        self._http = httpx.Client(base_url=base_url, headers=headers, timeout=timeout)

    def __enter__(self) -> GestureClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        self._http.close()

    # -- requests -----------------------------------------------------------------------------------

    @staticmethod
    def _files(audio: Path | bytes, transcript: Path | str | bytes | None) -> dict[str, Any]:
        data = audio.read_bytes() if isinstance(audio, Path) else audio
        files: dict[str, Any] = {"audio": ("speech.wav", data, "audio/wav")}
        if isinstance(transcript, Path):
            files["transcript"] = (transcript.name, transcript.read_bytes(), "application/octet-stream")
        elif transcript is not None:
            files["transcript"] = ("transcript", transcript if isinstance(transcript, bytes) else transcript.encode(),
                                   "text/plain")
        return files

    @staticmethod
    def _params(format: str, seed: int | None, model: str | None, fps: int, rotation: str,
                positions: bool, robot: str | None = None) -> dict[str, Any]:
        params: dict[str, Any] = {"format": format, "fps": fps, "positions": str(positions).lower()}
        if robot:  # the frames are the robot's joint angles: rotation does not apply
            params["robot"] = robot
        else:
            params["rotation"] = rotation
        if seed is not None:
            params["seed"] = seed
        if model:
            params["model"] = model
        return params

    @staticmethod
    def _raise_for(response: httpx.Response) -> None:
        if response.is_success:
            return
        response.read()
        try:
            problem = response.json()
        except ValueError:
            problem = {"detail": response.text}
        raise GestureServiceError(response.status_code, problem)

    def gestures(self, audio: Path | bytes, transcript: Path | str | bytes | None = None, *, format: str = "bvh",
                 seed: int | None = None, model: str | None = None, fps: int = 20, rotation: str = "euler",
                 positions: bool = False, robot: str | None = None) -> httpx.Response:
        """POST /v1/gestures for bvh or json; the response keeps the X-Gesture-* headers (seed, model)."""
        response = self._http.post("/v1/gestures", files=self._files(audio, transcript),
                                   params=self._params(format, seed, model, fps, rotation, positions, robot))
        self._raise_for(response)
        return response

    def gestures_bvh(self, audio: Path | bytes, transcript: Path | str | bytes | None = None, **options: Any) -> str:
        return self.gestures(audio, transcript, format="bvh", **options).text

    def gestures_json(self, audio: Path | bytes, transcript: Path | str | bytes | None = None,
                      **options: Any) -> dict[str, Any]:
        return self.gestures(audio, transcript, format="json", **options).json()

    def stream(self, audio: Path | bytes, transcript: Path | str | bytes | None = None, *, seed: int | None = None,
               model: str | None = None, fps: int = 20, rotation: str = "euler",
               positions: bool = False, robot: str | None = None) -> Iterator[dict[str, Any]]:
        """Yield the header, each frame as the server generates it, then the end object (NDJSON)."""
        for line in self.stream_lines(audio, transcript, seed=seed, model=model, fps=fps, rotation=rotation,
                                      positions=positions, robot=robot):
            yield json.loads(line)

    def stream_lines(self, audio: Path | bytes, transcript: Path | str | bytes | None = None, *,
                     seed: int | None = None, model: str | None = None, fps: int = 20, rotation: str = "euler",
                     positions: bool = False, robot: str | None = None) -> Iterator[str]:
        """:meth:`stream`'s objects as the server wrote them, a JSON text a line (to store byte for byte)."""
        params = self._params("jsonl", seed, model, fps, rotation, positions, robot)
        with self._http.stream("POST", "/v1/gestures", files=self._files(audio, transcript),
                               params=params) as response:
            self._raise_for(response)
            for line in response.iter_lines():
                if line:
                    yield line

    def models(self) -> dict[str, Any]:
        response = self._http.get("/v1/models")
        self._raise_for(response)
        return response.json()

    def ready(self) -> bool:
        return self._http.get("/health/ready").status_code == 200


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["batch"]:  # python -m app.client batch DIR --out DIR
        from app.batch_client import main as batch_main

        return batch_main(argv[1:])
    if argv[:1] == ["live"]:  # python -m app.client live speech.wav [--transcript words.json]
        from app.live_client import main as live_main

        return live_main(argv[1:])
    parser = argparse.ArgumentParser(prog="python -m app.client", description="Speech in, gestures out. Also: "
                                     "`python -m app.client batch DIR --out DIR` for a folder (a batch job), "
                                     "`python -m app.client live WAV` for live input (each has --help).")
    parser.add_argument("audio", type=Path, help="WAV file")
    parser.add_argument("--transcript", type=Path, help="words with times, in any format the service reads (JSON of "
                        "the service or an ASR, TextGrid, TSV, CTM, word-level SRT or WebVTT)")
    parser.add_argument("-o", "--output", type=Path, help="output file (default: stdout)")
    parser.add_argument("--url", default=default_url(), help="service base URL (default: $GESTURE_URL or "
                        "http://127.0.0.1:8000)")
    parser.add_argument("--api-key", default=default_api_key(), help=API_KEY_HELP)
    parser.add_argument("--format", choices=["bvh", "json", "jsonl"], default=None,
                        help="default: from the output suffix (.bvh, .json, .jsonl), else bvh")
    parser.add_argument("--seed", type=int)
    parser.add_argument("--model")
    parser.add_argument("--fps", type=int, choices=[20, 30, 60], default=20)
    parser.add_argument("--rotation", choices=["euler", "expmap", "quaternion"], default="euler")
    parser.add_argument("--positions", action="store_true")
    parser.add_argument("--robot", choices=["nao", "pepper"], help="the robot's joint angles instead of the skeleton")
    parser.add_argument("--naoqi", type=Path, help="with --robot: write a script that plays it with ALMotion")
    parser.add_argument("--ros", type=Path, help="with --robot: write a trajectory_msgs/JointTrajectory as JSON")
    args = parser.parse_args(argv)
    if (args.naoqi or args.ros) and not args.robot:
        parser.error("--naoqi and --ros need --robot nao or --robot pepper")
    suffix = args.output.suffix.lstrip(".") if args.output else ""
    fmt = args.format or (suffix if suffix in ("bvh", "json", "jsonl") else ("json" if args.robot else "bvh"))
    if args.robot and fmt == "bvh":
        parser.error("--robot gives joint angles, which a BVH cannot hold: use --format json or jsonl")
    if (args.naoqi or args.ros) and fmt != "json":
        parser.error("--naoqi and --ros are written from the whole motion: use --format json")
    options = {"seed": args.seed, "model": args.model, "fps": args.fps, "rotation": args.rotation,
               "positions": args.positions, "robot": args.robot}
    if (problem := url_problem(args.url) or missing_input(args.audio, args.transcript) or unwritable(args.output)):
        print(f"error: {problem}", file=sys.stderr)
        return 2
    # Written beside the output and renamed over it once all is in: a failed request leaves a file as it was.
    partial = args.output.with_name(f".{args.output.name}.partial") if args.output else None
    if args.robot and not args.output and (args.naoqi or args.ros):
        out = None  # only the robot files were asked for
    else:
        try:
            out = partial.open("w", encoding="utf-8") if partial else sys.stdout
        except OSError as exc:
            print(f"error: cannot write {args.output}: {exc.strerror}", file=sys.stderr)
            return 2
    done = False
    try:
        with GestureClient(args.url, api_key=args.api_key) as client:
            if fmt == "jsonl":
                header: dict[str, Any] = {}
                for line in client.stream_lines(args.audio, args.transcript, **options):
                    out.write(line + "\n")  # the server's bytes
                    out.flush()
                    header = header or json.loads(line)
                done = True
                print(f"seed {header.get('seed')}, model {header.get('model', {}).get('name')}", file=sys.stderr)
                return 0
            response = client.gestures(args.audio, args.transcript, format=fmt, **options)
            if out is not None:
                out.write(response.text)
            if args.naoqi or args.ros:
                from app.robot_files import joint_trajectory, naoqi_script

                motion = response.json()
                if args.naoqi:
                    args.naoqi.write_text(naoqi_script(motion), encoding="utf-8")
                if args.ros:
                    args.ros.write_text(json.dumps(joint_trajectory(motion)), encoding="utf-8")
            print(f"seed {response.headers.get('X-Gesture-Seed')}, model {response.headers.get('X-Gesture-Model')}, "
                  f"{response.headers.get('X-Gesture-Frames')} frames", file=sys.stderr)
            done = True
            return 0
    except GestureServiceError as exc:
        print(f"error: {exc}{KEY_HINT if exc.status == 401 else ''}", file=sys.stderr)
        return 1
    except httpx.HTTPError as exc:
        print(f"error: cannot reach {args.url}: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # a file that could not be read or written (permissions, a full disk)
        print(f"error: {exc.filename or 'a file'}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted: nothing was written", file=sys.stderr)
        return INTERRUPTED
    finally:
        if partial is not None and args.output and out is not None:
            out.close()
            if done:
                os.replace(partial, args.output)
            else:
                partial.unlink(missing_ok=True)


KEY_HINT = " (pass the key with --api-key KEY or in $GESTURE_API_KEY)"
INTERRUPTED = 130  # what a shell reports for a command stopped by Ctrl-C


def unwritable(output: Path | None) -> str | None:
    """Why ``output`` cannot be written, said before any request, else None."""
    if output is None:
        return None
    if output.is_dir():
        return f"cannot write {output}: it is a folder; give a file name"
    if not output.parent.is_dir():
        return f"cannot write {output}: the folder {output.parent} does not exist"
    return None


def url_problem(url: str) -> str | None:
    """Why ``url`` is no base URL of the service ("127.0.0.1:8000" lacks its scheme), else None."""
    if not url.startswith(("http://", "https://")):
        return f"the URL {url!r} needs its scheme: http://{url.split('://')[-1]} or https://…"
    return None


def missing_input(audio: Path, transcript: Path | None) -> str | None:
    """What is wrong with the files to send, said before any request (not a traceback), else None."""
    for path, what in ((audio, "audio"), (transcript, "transcript")):
        if path is not None and not path.is_file():
            return f"cannot read the {what} file {path}: {'it is a folder' if path.is_dir() else 'no such file'}"
    return None


if __name__ == "__main__":
    raise SystemExit(main())
