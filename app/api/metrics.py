"""Prometheus metrics: one CollectorRegistry per app (several apps in one process never collide)."""

from __future__ import annotations

import asyncio
import logging

from fastapi import APIRouter
from fastapi.responses import Response
from prometheus_client import (
    CONTENT_TYPE_LATEST,
    CollectorRegistry,
    Counter,
    Gauge,
    Histogram,
    ProcessCollector,
    disable_created_metrics,
    generate_latest,
)

from app.api.deps import Runtime, RuntimeDep
from app.errors import JobsUnavailable

# Seconds: from a health check (~1 ms) to a long utterance streamed at 60 FPS (~tens of seconds).
LATENCY_BUCKETS = (0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0, 30.0, 60.0, 120.0)


class Metrics:
    """The service's collectors, registered on their own registry."""

    def __init__(self) -> None:
        disable_created_metrics()  # no *_created series: they double the output and no dashboard reads them
        self.registry = CollectorRegistry(auto_describe=True)
        r = self.registry
        ProcessCollector(registry=r)  # process_resident_memory_bytes, process_cpu_seconds_total, open fds
        self.requests = Counter("gesture_http_requests_total", "HTTP requests by route template and status.",
                                ["method", "route", "status"], registry=r)
        self.latency = Histogram("gesture_http_request_duration_seconds",
                                 "Time from request start to the last byte of the response.",
                                 ["method", "route"], buckets=LATENCY_BUCKETS, registry=r)
        self.in_flight_requests = Gauge("gesture_http_requests_in_flight", "HTTP requests being served.", registry=r)
        self.inference_running = Gauge("gesture_inference_running", "Inference jobs running in a worker.",
                                       registry=r)
        self.inference_queued = Gauge("gesture_inference_queued", "Inference jobs admitted, waiting for a worker.",
                                      registry=r)
        self.rejected = Counter("gesture_inference_rejected_total", "Requests refused with 503: queue full.",
                                registry=r)
        self.frames = Counter("gesture_frames_generated_total", "Model frames generated (20 FPS).", ["model"],
                              registry=r)
        self.live_sessions = Gauge("gesture_live_sessions", "Open WS /v1/live sessions.", registry=r)
        self.models_ready = Gauge("gesture_models_ready", "Bundles loaded and served.", registry=r)
        self.models_failed = Gauge("gesture_models_failed", "Bundles that failed their checks.", registry=r)
        self.jobs = Gauge("gesture_jobs", "Batch jobs in the job store by state.", ["state"], registry=r)
        self.job_queue_depth = Gauge("gesture_job_queue_depth", "Job items waiting in the queue.", registry=r)
        self.job_items = Counter("gesture_job_items_total", "Job items finished by this process, by status.",
                                 ["status"], registry=r)

    def render(self) -> bytes:
        return generate_latest(self.registry)


router = APIRouter(tags=["operations"])


@router.get(
    "/metrics",
    operation_id="getMetrics",
    summary="Prometheus metrics",
    response_class=Response,
    responses={200: {"content": {CONTENT_TYPE_LATEST.split(";")[0]: {"schema": {"type": "string"}}},
                     "description": "Prometheus text exposition format 0.0.4."}},
)
async def get_metrics(runtime: RuntimeDep) -> Response:
    """Prometheus text exposition (never waits on inference)."""
    if runtime.jobs is not None:
        await asyncio.to_thread(_observe_jobs, runtime)
    return Response(runtime.metrics.render(), media_type=CONTENT_TYPE_LATEST)


def _observe_jobs(runtime: Runtime) -> None:
    """Jobs by state and queue depth, read from the shared store at scrape time (so every replica agrees)."""
    assert runtime.jobs is not None
    try:
        for state, count in runtime.jobs.counts().items():
            runtime.metrics.jobs.labels(state).set(count)
        runtime.metrics.job_queue_depth.set(runtime.jobs.queue.pending())
    except JobsUnavailable as exc:  # the store is down (said once per scrape, not with a traceback)
        logging.getLogger("app.api").warning("job metrics unavailable", extra={"error": exc.detail[:200]})
    except Exception:  # a bug: the rest of the metrics still answer
        logging.getLogger("app.api").warning("job metrics unavailable", exc_info=True)
