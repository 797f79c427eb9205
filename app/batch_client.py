"""`python -m app.client batch DIR --out DIR`: a folder of speech in, a folder of motion out, through /v1/jobs.

The folder is a GENEA release (``Audio/`` + ``Transcripts/``, or ``wav/`` + ``tsv/``) or WAVs beside their
transcripts; files pair by stem. The job's Idempotency-Key is a digest of the contents and options, so a
second run (after a crash, a lost connection or Ctrl-C) finds the same job and downloads only what is
missing instead of submitting again: the out folder's record (``.gesture-batch``) says which files that
job wrote there, so files of other runs or options are replaced, not taken for results. Needs only httpx.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import re
import sys
import time
from pathlib import Path
from urllib.parse import unquote
from typing import Any, TextIO

import httpx

from app.client import API_KEY_HELP, INTERRUPTED, default_api_key, default_url, url_problem

TRANSCRIPT_SUFFIXES = (".json", ".tsv", ".textgrid", ".srt", ".vtt", ".txt")
DONE = ("succeeded", "failed", "cancelled")
SUBMIT_TRIES = 6  # a busy service is asked this many times in all
MAX_WAIT = 60.0  # seconds between tries at most, whatever Retry-After says


class BatchError(Exception):
    """The folder cannot be submitted as it is (the message says why)."""


def collect(folder: Path) -> list[tuple[str, Path, Path | None]]:
    """(stem, wav, transcript or None) for every WAV under ``folder``; stems must be unique, and every
    transcript must have its WAV."""
    wavs: dict[str, Path] = {}
    transcripts: dict[str, Path] = {}
    for path in sorted(folder.rglob("*")):
        if not path.is_file() or path.name.startswith("."):
            continue
        suffix = path.suffix.lower()
        target = wavs if suffix == ".wav" else transcripts if suffix in TRANSCRIPT_SUFFIXES else None
        if target is None:
            continue
        if path.stem in target:
            kind = "WAVs" if target is wavs else "transcripts"
            raise BatchError(f"two {kind} named {path.stem!r}: {target[path.stem]} and {path}; a name pairs one WAV "
                             "with one transcript, so keep one of them in the folder or rename the other")
        target[path.stem] = path
    if not wavs:
        raise BatchError(f"no .wav files under {folder}")
    orphans = sorted(set(transcripts) - set(wavs))
    if orphans:  # the service refuses such a job; a name that does not pair is a mistake to fix before sending
        listed = ", ".join(str(transcripts[stem]) for stem in orphans[:3]) + (" and more" if len(orphans) > 3 else "")
        raise BatchError(f"{len(orphans)} transcript(s) with no WAV of the same name: {listed}; a transcript pairs with "
                         f"the WAV of its name ({orphans[0]}.wav), so rename one of them or move the transcript away")
    return [(stem, wav, transcripts.get(stem)) for stem, wav in sorted(wavs.items())]


def content_key(items: list[tuple[str, Path, Path | None]], params: dict[str, Any]) -> str:
    """The same folder and options always give the same key: a resubmission finds the earlier job."""
    digest = hashlib.sha256(json.dumps(params, sort_keys=True).encode())
    for stem, wav, transcript in items:
        digest.update(stem.encode() + b"\0" + hashlib.sha256(wav.read_bytes()).digest())
        if transcript is not None:
            digest.update(hashlib.sha256(transcript.read_bytes()).digest())
    return "batch-" + digest.hexdigest()[:40]


def progress(job: dict[str, Any], out: TextIO) -> None:
    counts, total = job["counts"], len(job["items"])
    done = sum(counts[s] for s in DONE)
    bar = "#" * round(30 * done / total)
    out.write(f"\r[{bar:<30}] {done}/{total} done ({counts['succeeded']} ok, {counts['failed']} failed, "
              f"{counts['running']} running)  ")
    out.flush()


def run_batch(url: str, folder: Path, out_dir: Path, params: dict[str, Any], api_key: str | None = None,
              poll: float = 1.0, stream: TextIO = sys.stderr) -> int:
    """Submit (or find) the job, wait with a progress bar, download every result; 0 when all succeeded."""
    if out_dir.exists() and not out_dir.is_dir():
        raise BatchError(f"--out {out_dir} is a file; give a folder for the results")
    items = collect(folder)
    key = content_key(items, params)
    headers = {"Authorization": f"Bearer {api_key}"} if api_key else {}
    out_dir.mkdir(parents=True, exist_ok=True)
    with httpx.Client(base_url=url, headers=headers, timeout=600) as http:
        files: list[tuple[str, tuple[str, bytes, str]]] = []
        for stem, wav, transcript in items:
            files.append(("audio", (f"{stem}.wav", wav.read_bytes(), "audio/wav")))
            if transcript is not None:
                files.append(("transcript", (stem + transcript.suffix, transcript.read_bytes(), "text/plain")))
        response = _submit(http, params, files, key, stream)
        if response.status_code != 202:
            stream.write(f"error: {response.status_code} {_detail(response)}\n")
            return 1
        job = response.json()
        resumed = response.headers.get("Idempotent-Replayed") == "true"
        stream.write(f"job {job['id']} ({len(items)} items){', resumed' if resumed else ''}\n")
        downloads = Downloads(out_dir, job["id"])
        while True:
            progress(job, stream)
            for item in job["items"]:
                _download(http, item, downloads)
            if job["status"] in DONE:
                break
            time.sleep(poll)
            job = http.get(f"/v1/jobs/{job['id']}").json()
        stream.write("\n")
        for item in job["items"]:
            if item["status"] != "succeeded":
                reason = (item.get("error") or {}).get("detail", item["status"])
                stream.write(f"{item['name']}: {item['status']}: {reason}\n")
        return 0 if job["status"] == "succeeded" else 1


def _submit(http: httpx.Client, params: dict[str, Any], files: list[Any], key: str, stream: TextIO) -> httpx.Response:
    """POST the job; a busy service (503) is asked again after its Retry-After, a few times. The same
    Idempotency-Key makes a retry safe: a submission that did land is found, not made twice."""
    for attempt in range(1, SUBMIT_TRIES + 1):
        response = http.post("/v1/jobs", params=params, files=files, headers={"Idempotency-Key": f'"{key}"'})
        if response.status_code != 503 or attempt == SUBMIT_TRIES:
            return response
        retry = response.headers.get("retry-after", "")
        wait = min(float(retry), MAX_WAIT) if retry.isdigit() else 5.0
        stream.write(f"busy: {_detail(response)} (try {attempt} of {SUBMIT_TRIES}; again in {wait:g} s)\n")
        time.sleep(wait)
    raise AssertionError("unreachable")


class Downloads:
    """Which results the out folder holds, and of which job: a record beside them (RECORD), so a second run skips
    exactly the files this job wrote and that are still as written. Any other file there, a result of other
    options or seed, or one edited since, is no reason to skip: the item is downloaded over it."""

    def __init__(self, out_dir: Path, job_id: str) -> None:
        self.out_dir, self.path = out_dir, out_dir / RECORD
        try:
            record = json.loads(self.path.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            record = {}
        same = isinstance(record, dict) and record.get("job") == job_id and isinstance(record.get("files"), dict)
        self.files: dict[str, dict[str, str]] = record["files"] if same else {}
        self.job_id = job_id
        self.checked: set[str] = set()  # verified or written by this run: not hashed again at each poll

    def wanted(self, name: str) -> bool:
        if name in self.checked:
            return False
        entry = self.files.get(name)
        path = self.out_dir / entry["file"] if isinstance(entry, dict) and "file" in entry else None
        if path is not None and path.is_file() and _sha256(path.read_bytes()) == entry.get("sha256"):
            self.checked.add(name)
            return False
        return True

    def save(self, name: str, filename: str, data: bytes) -> None:
        target = self.out_dir / Path(filename).name
        partial = target.with_name(f".{target.name}.partial")
        partial.write_bytes(data)
        os.replace(partial, target)
        self.files[name] = {"file": target.name, "sha256": _sha256(data)}
        self.checked.add(name)
        record = self.path.with_name(f"{RECORD}.partial")
        record.write_text(json.dumps({"job": self.job_id, "files": self.files}, indent=1), encoding="utf-8")
        os.replace(record, self.path)


RECORD = ".gesture-batch"  # no .json suffix: a glob for the results (*.json) does not take it


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _download(http: httpx.Client, item: dict[str, Any], downloads: Downloads) -> None:
    if item["status"] != "succeeded" or not item["result"] or not downloads.wanted(item["name"]):
        return
    response = http.get(item["result"])
    response.raise_for_status()
    downloads.save(item["name"], _attachment_name(response.headers.get("Content-Disposition", "")) or item["name"],
                   response.content)


def _attachment_name(disposition: str) -> str | None:
    """RFC 6266: filename*=utf-8''... (a name that is not ASCII) wins over the plain filename="..."."""
    if match := re.search(r"filename\*\s*=\s*([\w-]+)'[^']*'([^;\s]+)", disposition):
        return unquote(match.group(2), encoding=match.group(1))
    match = re.search(r'filename\s*=\s*"([^"]*)"', disposition)
    return match.group(1) if match else None


def _detail(response: httpx.Response) -> str:
    try:
        return str(response.json().get("detail", response.text))
    except ValueError:
        return response.text


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="python -m app.client batch", description=__doc__.splitlines()[0])
    parser.add_argument("folder", type=Path, help="WAVs with transcripts by stem, or a GENEA release folder")
    parser.add_argument("--out", type=Path, required=True, help="folder for the results (one file per item)")
    parser.add_argument("--url", default=default_url(), help="service base URL (default: $GESTURE_URL or "
                        "http://127.0.0.1:8000)")
    parser.add_argument("--api-key", default=default_api_key(), help=API_KEY_HELP)
    parser.add_argument("--format", choices=["bvh", "json", "jsonl"], default="bvh")
    parser.add_argument("--seed", type=int, default=0, help="one seed for every item (default 0: reproducible)")
    parser.add_argument("--model")
    parser.add_argument("--fps", type=int, choices=[20, 30, 60], default=20)
    parser.add_argument("--rotation", choices=["euler", "expmap", "quaternion"], help="default: euler (not with --robot)")
    parser.add_argument("--positions", action="store_true", help="joint positions (cm) too (json, jsonl; not with --robot)")
    parser.add_argument("--robot", choices=["nao", "pepper"], help="the robot's joint angles (json, jsonl)")
    args = parser.parse_args(argv)
    if args.robot and args.format == "bvh":
        parser.error("--robot gives joint angles, which a BVH cannot hold: use --format json or jsonl")
    params: dict[str, Any] = {"format": args.format, "seed": args.seed, "fps": args.fps}
    params |= {"positions": "true"} if args.positions else {}
    params |= {k: v for k, v in (("model", args.model), ("robot", args.robot), ("rotation", args.rotation)) if v}
    if (problem := url_problem(args.url)) is not None:
        print(f"error: {problem}", file=sys.stderr)
        return 2
    try:
        return run_batch(args.url, args.folder, args.out, params, api_key=args.api_key)
    except BatchError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    except httpx.HTTPError as exc:
        print(f"\nerror: cannot reach {args.url}: {exc}; run the same command again to resume", file=sys.stderr)
        return 2
    except OSError as exc:  # the out folder cannot be written (permissions, a full disk)
        print(f"\nerror: {exc.filename or args.out}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("\ninterrupted: run the same command again to resume (the job goes on in the service)", file=sys.stderr)
        return INTERRUPTED
