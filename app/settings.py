"""Service settings: one pydantic-settings class, read from ``GESTURE_*`` environment variables.

Built by ``create_app(settings)`` or by ``python -m app`` (flags override the environment), never at import
time, so tests can run several differently configured apps in one process.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Annotated, Literal

from pydantic import Field, field_validator
from pydantic_settings import BaseSettings, NoDecode, SettingsConfigDict


def _beside_or_here(name: str) -> Path:
    """The checkout's folder beside the package; once installed into a venv the package is alone, so the folder
    of that name in the working directory."""
    beside = Path(__file__).resolve().parent.parent / name
    return beside if beside.is_dir() else Path.cwd() / name


DEFAULT_MODEL_STORE = _beside_or_here("model_store")  # the committed store; the image sets GESTURE_MODEL_STORE
DEFAULT_EXAMPLES = _beside_or_here("examples")  # the viewer's "try the example"

CommaList = Annotated[list[str], NoDecode]
JOB_STORE_SCHEMES = ("sqlite:///", "redis://", "rediss://", "unix://")
_ORIGIN = re.compile(r"[a-z][a-z0-9+.-]*://(\[[0-9a-f:.]+\]|[^/:?#\[\]@\s]+)(:\d{1,5})?", re.IGNORECASE)


class Settings(BaseSettings):
    """Every knob of the HTTP service; the defaults suit one small container."""

    model_config = SettingsConfigDict(env_prefix="GESTURE_", extra="ignore")

    model_store: Path = Field(
        DEFAULT_MODEL_STORE,
        description="Folder of bundles: every sub-folder with a manifest.json is served (text-encoders/ is shared).",
    )
    default_model: str | None = Field(
        None, description="Bundle used when a request names none; unset = the first valid bundle by name."
    )
    data_dir: Path = Field(Path("var"), description="Job state and results of batch jobs.")
    examples_dir: Path = Field(DEFAULT_EXAMPLES, description="The example utterance the viewer offers (speech.wav, "
                                                             "words.json, words.TextGrid); absent = no example.")

    host: str = "127.0.0.1"
    port: int = Field(8000, ge=0, le=65535)
    log_level: Literal["debug", "info", "warning", "error"] = Field("info", description="Least severe log lines written.")

    max_upload_bytes: int = Field(50 * 1024 * 1024, ge=1, description="Whole request body, counted as it arrives.")
    max_audio_seconds: float = Field(300.0, gt=0, description="Longest audio accepted, in seconds.")
    max_words: int = Field(5000, ge=1, description="Most words accepted in one transcript.")
    max_transcript_bytes: int = Field(2 * 1024 * 1024, ge=1, description="Largest transcript, file or text field.")

    workers: int = Field(2, ge=1, description="Inference requests run at once (threads off the event loop).")
    queue_size: int = Field(8, ge=0, description="Requests that may wait for a worker; beyond it → 503.")
    max_live_sessions: int = Field(4, ge=0, description="Open WS /v1/live sessions at once; beyond it a new one "
                                   "is refused (close 1008).")
    encoder_threads: int = Field(2, ge=1, description="Speech-encoder blocks computed side by side, one thread "
                                 "each, while a request runs alone (overlapping requests encode on their own "
                                 "worker thread): a lone request is about twice as fast on two cores, for the "
                                 "same CPU time. 1 turns it off.")
    retry_after_seconds: int = Field(2, ge=1, description="Retry-After sent with 503 when the queue is full.")
    header_timeout_seconds: float = Field(10.0, gt=0, description="Request line and headers must arrive within this.")
    keep_alive_seconds: float = Field(5.0, gt=0, description="Idle keep-alive connections are closed after this.")
    body_timeout_seconds: float = Field(30.0, gt=0, description="An upload that sends nothing this long → 408.")
    min_upload_bytes_per_second: float = Field(
        4096.0, ge=0, description="An upload slower than this over a body timeout's span of waiting → 408.")
    shutdown_grace_seconds: float = Field(30.0, ge=0, description="How long shutdown waits for in-flight work.")

    jobs_url: str | None = Field(
        None, description="Job store and queue: unset = SQLite under data_dir (one machine); redis://host:port/db "
        "for replicas that share Redis and the data directory.")
    job_workers: int = Field(1, ge=0, description="Job worker threads in this process; 0 = an API-only replica.")
    job_lease_seconds: float = Field(
        30.0, gt=0, description="A running item's lease; an item whose worker stopped renewing it is run again.")
    job_retention_seconds: float = Field(
        7 * 24 * 3600.0, gt=0, description="Finished jobs and their files are removed after this long.")
    max_job_items: int = Field(100, ge=1, description="Most items (audio files) in one job.")
    max_job_audio_seconds: float = Field(3600.0, gt=0, description="Most seconds of audio in one job, all items.")
    max_active_jobs: int = Field(50, ge=1, description="Jobs queued or running at once; beyond it POST → 503.")
    max_job_upload_bytes: int = Field(512 * 1024 * 1024, ge=1, description="Whole body of POST /v1/jobs.")
    max_job_uploads: int = Field(
        4, ge=1, description="Job submissions read at once (each spools up to the upload limit to the temp "
        "directory); beyond it POST /v1/jobs → 503 before its body is read.")

    api_keys: CommaList = Field(
        default_factory=list, description="Accepted Bearer tokens, comma-separated; empty = no auth."
    )
    cors_origins: CommaList = Field(
        default_factory=list, description="Origins allowed by CORS, comma-separated; '*' for any; empty = off."
    )

    allowed_hosts: CommaList = Field(
        default_factory=list, description="Host names requests may carry, comma-separated ('*.example.com' for a "
        "domain's); empty = any. Set it where the service is reachable by name, against DNS rebinding.")

    @field_validator("jobs_url")
    @classmethod
    def _known_store(cls, value: str | None) -> str | None:
        """Refused at start, not by a 503 on every job request once serving."""
        if value and not value.startswith(JOB_STORE_SCHEMES):
            raise ValueError(f"the job store is sqlite:///PATH or redis://HOST:PORT/DB (also rediss://, unix://), "
                             f"not {value.split(':')[0][:20]}:")
        return value or None

    @field_validator("cors_origins")
    @classmethod
    def _origins(cls, value: list[str]) -> list[str]:
        """An origin as browsers send it, scheme://host[:port]; "https://x.example/" would never match one."""
        for origin in value:
            if origin not in ("*", "null") and not _ORIGIN.fullmatch(origin):  # "null": pages opened from file://
                raise ValueError(f"{origin[:80]!r} is not an origin: write scheme://host[:port] without a path or "
                                 "trailing slash, like https://app.example.com, or '*' for any")
        return value

    @field_validator("log_level", mode="before")
    @classmethod
    def _lower(cls, value: object) -> object:
        return value.strip().lower() if isinstance(value, str) else value  # INFO as logging spells it

    @field_validator("api_keys", "cors_origins", "allowed_hosts", mode="before")
    @classmethod
    def _split_commas(cls, value: object) -> object:
        """Environment variables hold one string: ``a,b`` (a JSON list is accepted too)."""
        if isinstance(value, str):
            text = value.strip()
            if text.startswith("[") and text.endswith("]"):
                import json

                try:
                    return json.loads(text)
                except ValueError:  # "[::1]": an IPv6 literal, not a JSON list
                    pass
            return [part.strip() for part in text.split(",") if part.strip()]
        return value
