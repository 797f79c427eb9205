"""Liveness and readiness, plus the Open Inference Protocol (v2) aliases; never behind auth or the pool."""

from __future__ import annotations

from fastapi import APIRouter, Request
from fastapi.responses import JSONResponse

from app.api.deps import RuntimeDep
from app.api.problems import problem_response
from app.api.schemas import Liveness, OipLive, OipReady, Readiness, problem_responses

router = APIRouter(tags=["health"])
_NOT_READY = problem_responses(503)


@router.get("/health/live", operation_id="getLiveness", summary="Liveness", response_model=Liveness)
async def live() -> Liveness:
    """The process answers (it does not look at models)."""
    return Liveness()


@router.get("/health/ready", operation_id="getReadiness", summary="Readiness", response_model=Readiness,
            responses=_NOT_READY)
async def ready(request: Request, runtime: RuntimeDep) -> Readiness | JSONResponse:
    """Ready when the default model is loaded; otherwise 503 saying why (and each bundle's state)."""
    ok, why = runtime.store.readiness()
    models = [s.summary() for s in runtime.store.bundles.values()]
    if not ok:
        return problem_response(request, 503, "not-ready", "The service is not ready", why,
                                {"Retry-After": "1"}, models=models)
    pool = runtime.pool
    return Readiness(detail=why, default_model=runtime.store.default, models=models, workers=pool.workers,
                     capacity=pool.capacity, admitted=pool.admitted)


@router.get("/v2/health/live", operation_id="getOipLiveness", summary="Liveness (Open Inference Protocol)",
            response_model=OipLive)
async def oip_live() -> OipLive:
    return OipLive(live=True)


@router.get("/v2/health/ready", operation_id="getOipReadiness", summary="Readiness (Open Inference Protocol)",
            response_model=OipReady, responses=_NOT_READY)
async def oip_ready(request: Request, runtime: RuntimeDep) -> OipReady | JSONResponse:
    ok, why = runtime.store.readiness()
    if not ok:
        return problem_response(request, 503, "not-ready", "The service is not ready", why,
                                {"Retry-After": "1"}, ready=False)
    return OipReady(ready=True)
