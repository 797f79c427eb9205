"""create_app(settings): the FastAPI application, its runtime (store, pool, metrics) and middleware."""

from __future__ import annotations

import asyncio
import logging
import os
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from typing import Any

from fastapi import FastAPI
from fastapi.openapi.utils import get_openapi

from app import __version__
from app.api import gestures, health, jobs, live, metrics, models, problems, transcripts, viewer
from app.api.deps import Runtime
from app.api.file_responses import StaticFilesOrHead
from app.api.metrics import Metrics
from app.api.middleware import (
    AdmissionMiddleware,
    HeadAsGetMiddleware,
    BodyLimitMiddleware,
    ProblemCORSMiddleware,
    RangeMiddleware,
    RequestContextMiddleware,
)
from app.api.request_head import AllowedHostsMiddleware, RequestHeadMiddleware
from app.api.schemas import GestureMotion, Problem
from app.pool import InferencePool
from app.inference.store import ModelStore
from app.jobs import build_jobs
from app.service import GestureService, Limits
from app.settings import Settings

log = logging.getLogger("app")
EXPOSED_HEADERS = ["Location", "Retry-After", "Content-Disposition", "Idempotent-Replayed", "X-Request-ID", "X-Gesture-Seed", "X-Gesture-Model",
                   "X-Gesture-Transcript", "X-Gesture-Frames", "X-Gesture-FPS"]


def build_runtime(settings: Settings) -> Runtime:
    """The objects one app owns; nothing global, so several apps can live in one process."""
    m = Metrics()
    store = ModelStore(settings.model_store, default=settings.default_model, threads=settings.encoder_threads)
    pool = InferencePool(settings.workers, settings.queue_size, retry_after=settings.retry_after_seconds,
                         running=m.inference_running, queued=m.inference_queued, on_reject=m.rejected.inc)
    service = GestureService(store, pool, Limits(settings.max_audio_seconds, settings.max_words),
                             on_frames=lambda model, n: m.frames.labels(model).inc(n))
    runtime = Runtime(settings=settings, store=store, pool=pool, service=service, metrics=m)
    service.busy_elsewhere = lambda: runtime.live_sessions > 0  # live input needs its share of the cores at once
    return runtime


async def _load_models(runtime: Runtime) -> None:
    """Load the bundles off the event loop, so liveness answers (and readiness says 'loading') meanwhile."""
    await asyncio.to_thread(runtime.store.load)
    states = [s.state for s in runtime.store.bundles.values()]
    runtime.metrics.models_ready.set(states.count("ready"))
    runtime.metrics.models_failed.set(states.count("failed"))
    ok, why = runtime.store.readiness()
    (log.info if ok else log.warning)("readiness", extra={"ready": ok, "detail": why})
    if runtime.runner is not None:  # items need the models: workers start once they are loaded
        runtime.runner.start()


def open_jobs(runtime: Runtime) -> None:
    """Open the job store and queue; on failure the service still serves /v1/gestures and jobs answer 503."""
    try:
        runtime.jobs, runtime.runner = build_jobs(runtime.settings, runtime.service,
                                                  on_item=lambda status: runtime.metrics.job_items.labels(status).inc())
    except Exception:
        log.exception("the job store could not be opened; /v1/jobs answers 503",
                      extra={"jobs_url": _redact(runtime.settings.jobs_url), "data_dir": str(runtime.settings.data_dir)})


def _redact(url: str | None) -> str | None:
    """A URL without its password, for logs."""
    if url and "@" in url:
        scheme, rest = url.split("://", 1)
        return f"{scheme}://***@{rest.rsplit('@', 1)[1]}"
    return url


def create_app(settings: Settings | None = None) -> FastAPI:
    """The service for ``settings`` (default: read from GESTURE_* environment variables)."""
    settings = settings or Settings()
    runtime = build_runtime(settings)

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        if "GESTURE_ORT_THREADS" in os.environ:  # renamed: a pinned value must not be ignored without a word
            log.warning("GESTURE_ORT_THREADS is no longer read; set GESTURE_ENCODER_THREADS (blocks encoded side by "
                        "side for a request that runs alone, default 2; 1 turns it off)")
        runtime.store.discover()
        await asyncio.to_thread(open_jobs, runtime)
        loading = asyncio.create_task(_load_models(runtime))
        yield
        # uvicorn has already let in-flight requests finish (graceful shutdown); wait for any job still running.
        await loading
        if runtime.runner is not None:  # running items go back to the queue for another worker
            await asyncio.to_thread(runtime.runner.stop, settings.shutdown_grace_seconds)
        await asyncio.to_thread(runtime.pool.close, True)

    app = FastAPI(
        title="Speech-Gesture GAN",
        version=__version__,
        summary="Speech in, upper-body gestures out: BVH, JSON, or frames streamed as they are generated.",
        lifespan=lifespan,
        # No trailing-slash redirects: Starlette builds them from the Host header (an open redirect).
        redirect_slashes=False,
        docs_url=None,  # served by app.api.viewer from local assets (no CDN)
        redoc_url=None,
    )
    app.state.runtime = runtime
    problems.install(app)
    app.include_router(gestures.router)
    app.include_router(models.router)
    app.include_router(jobs.router)
    app.include_router(live.router)
    app.include_router(health.router)
    app.include_router(metrics.router)
    app.include_router(transcripts.router)
    app.include_router(viewer.router)
    app.add_api_websocket_route("/{path:path}", problems.websocket_not_found)  # last: after every real route
    app.mount("/static", StaticFilesOrHead(directory=viewer.STATIC), name="static")

    # Last added = outermost: request context wraps the head's checks (Host, framing) wraps the allowed hosts
    # wraps CORS wraps the body limit wraps admission wraps HEAD-as-GET
    # wraps byte ranges wraps the routes.
    app.add_middleware(RangeMiddleware)
    app.add_middleware(HeadAsGetMiddleware)
    app.add_middleware(AdmissionMiddleware, pool=runtime.pool)
    app.add_middleware(BodyLimitMiddleware, max_bytes=settings.max_upload_bytes,
                       per_path={"/v1/jobs": (settings.max_job_upload_bytes, "GESTURE_MAX_JOB_UPLOAD_BYTES")},
                       stall_seconds=settings.body_timeout_seconds, min_rate=settings.min_upload_bytes_per_second)
    if settings.cors_origins:
        app.add_middleware(
            ProblemCORSMiddleware,
            allow_origins=settings.cors_origins,
            allow_methods=["GET", "POST", "DELETE", "OPTIONS"],
            allow_headers=["Authorization", "Content-Type", "X-Request-ID", "Idempotency-Key"],
            expose_headers=EXPOSED_HEADERS,
        )
    if settings.allowed_hosts:
        app.add_middleware(AllowedHostsMiddleware, hosts=settings.allowed_hosts)
    app.add_middleware(RequestHeadMiddleware)
    app.add_middleware(RequestContextMiddleware, metrics=runtime.metrics)
    app.openapi = lambda: _openapi(app)  # type: ignore[method-assign]
    return app


def _openapi(app: FastAPI) -> dict[str, Any]:
    """FastAPI's schema plus the models only referenced from hand-written content (problem+json, JSON body)."""
    if app.openapi_schema is None:
        schema = get_openapi(title=app.title, version=app.version, summary=app.summary, routes=app.routes)
        components = schema.setdefault("components", {}).setdefault("schemas", {})
        problem = {"application/problem+json": {"schema": {"$ref": "#/components/schemas/Problem"}}}
        for path in schema["paths"].values():  # FastAPI's default 422 says application/json; ours is a problem
            for operation in path.values():
                response = operation.get("responses", {}).get("422")
                if response and "application/json" in response.get("content", {}):
                    operation["responses"]["422"] = {"description": "Invalid parameters.", "content": problem}
        components.pop("HTTPValidationError", None)
        components.pop("ValidationError", None)
        for model in (Problem, GestureMotion):
            extra = model.model_json_schema(ref_template="#/components/schemas/{model}")
            components.update(extra.pop("$defs", {}))
            components[model.__name__] = extra
        schema["components"]["schemas"] = dict(sorted(components.items()))
        app.openapi_schema = schema
    return app.openapi_schema
