"""Liveness and readiness, plus the Open Inference Protocol (v2) aliases; never behind auth or the pool.

These are open endpoints: they say each bundle's state but not its error text or any path (those are
for the log and the authenticated /v1/models). GET and HEAD both answer, for probes and load balancers.
"""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Request
from fastapi.responses import JSONResponse

from app import __version__
from app.api.deps import Runtime, RuntimeDep
from app.api.problems import problem_response
from app.api.schemas import (
    Liveness, OipLive, OipModelMetadata, OipModelReady, OipReady, OipServerMetadata, Readiness, problem_responses,
)
from app.errors import shortened
from app.inference.store import BundleStatus

router = APIRouter(tags=["health"])
_NOT_READY = problem_responses(503)


def _public_models(runtime: RuntimeDep) -> list[dict[str, Any]]:
    return [{k: v for k, v in s.summary().items() if k != "error"} for s in runtime.store.bundles.values()]


def _not_ready(request: Request, runtime: RuntimeDep, why: str, **extra: Any) -> JSONResponse:
    """503; Retry-After only while loading: a bundle that failed its checks will not be ready in a second."""
    headers = {"Retry-After": "1"} if runtime.store.retryable else None
    return problem_response(request, 503, "not-ready", "The service is not ready", why, headers, **extra)


@router.get("/health/live", operation_id="getLiveness", summary="Liveness",
                  response_model=Liveness)
async def live() -> Liveness:
    """The process answers (it does not look at models)."""
    return Liveness()


@router.get("/health/ready", operation_id="getReadiness", summary="Readiness",
                  response_model=Readiness, responses=_NOT_READY)
async def ready(request: Request, runtime: RuntimeDep) -> Readiness | JSONResponse:
    """Ready when the default model is loaded; otherwise 503 saying why (and each bundle's state)."""
    ok, why = runtime.store.readiness()
    models = _public_models(runtime)
    if not ok:
        return _not_ready(request, runtime, why, models=models)
    pool = runtime.pool
    return Readiness(detail=why, default_model=runtime.store.default, models=models, workers=pool.workers,
                     capacity=pool.capacity, admitted=pool.admitted)


@router.get("/v2/health/live", operation_id="getOipLiveness",
                  summary="Liveness (Open Inference Protocol)", response_model=OipLive)
async def oip_live() -> OipLive:
    return OipLive(live=True)


@router.get("/v2/health/ready", operation_id="getOipReadiness",
                  summary="Readiness (Open Inference Protocol)", response_model=OipReady, responses=_NOT_READY)
async def oip_ready(request: Request, runtime: RuntimeDep) -> OipReady | JSONResponse:
    ok, why = runtime.store.readiness()
    if not ok:
        return _not_ready(request, runtime, why, ready=False)
    return OipReady(ready=True)


def _oip_bundle(name: str, version: str | None, request: Request, runtime: Runtime,
                loaded: bool) -> BundleStatus | JSONResponse:
    """The bundle ``name`` (at ``version``, where a path names one), or the 404 or 503 that says why not.

    ``loaded``: a bundle must have its model to answer (metadata); readiness answers for any state."""
    status = runtime.store.bundles.get(name)
    if status is None:
        return problem_response(request, 404, "model-not-found", "No such model",
                                f"There is no model {shortened(name)!r}; the bundles are listed by GET /v1/models.")
    served = status.model.version if status.model is not None else None
    if version is not None and served is not None and version != served:
        return problem_response(request, 404, "model-not-found", "No such model version",
                                f"Model {name!r} is served at version {served}, not {shortened(version)!r}; a bundle "
                                "is served at one version (leave versions/... out of the path, or name that one).")
    if (loaded and status.model is None) or (not loaded and status.state != "ready"):
        headers = {"Retry-After": "1"} if status.state == "loading" else None
        return problem_response(request, 503, "not-ready", "The model is not ready", f"Model {name!r} is {status.state}.",
                                headers, name=name, ready=False)
    return status


@router.get("/v2/models/{name}/ready", operation_id="getOipModelReady",
                  summary="One model's readiness (Open Inference Protocol)", response_model=OipModelReady,
                  responses=problem_responses(404, 503))
async def oip_model_ready(name: str, request: Request, runtime: RuntimeDep) -> OipModelReady | JSONResponse:
    status = _oip_bundle(name, None, request, runtime, loaded=False)
    return status if isinstance(status, JSONResponse) else OipModelReady(name=name, ready=True)


@router.get("/v2/models/{name}/versions/{version}/ready", operation_id="getOipModelVersionReady",
            summary="One model version's readiness (Open Inference Protocol)", response_model=OipModelReady,
            responses=problem_responses(404, 503))
async def oip_model_version_ready(name: str, version: str, request: Request,
                                  runtime: RuntimeDep) -> OipModelReady | JSONResponse:
    status = _oip_bundle(name, version, request, runtime, loaded=False)
    return status if isinstance(status, JSONResponse) else OipModelReady(name=name, ready=True)


@router.get("/v2", operation_id="getOipServerMetadata", summary="Server metadata (Open Inference Protocol)",
            response_model=OipServerMetadata)
async def oip_server() -> OipServerMetadata:
    return OipServerMetadata(name="speech-gesture-gan", version=__version__, extensions=[])


@router.get("/v2/models/{name}", operation_id="getOipModelMetadata",
            summary="One model's metadata (Open Inference Protocol)", response_model=OipModelMetadata,
            responses=problem_responses(404, 503))
async def oip_model(name: str, request: Request, runtime: RuntimeDep) -> OipModelMetadata | JSONResponse:
    """The bundle's inputs and outputs as OIP tensors; inference itself is POST /v1/gestures (audio and a
    transcript are files, not tensors a client could lay out)."""
    return _oip_metadata(_oip_bundle(name, None, request, runtime, loaded=True))


@router.get("/v2/models/{name}/versions/{version}", operation_id="getOipModelVersionMetadata",
            summary="One model version's metadata (Open Inference Protocol)", response_model=OipModelMetadata,
            responses=problem_responses(404, 503))
async def oip_model_version(name: str, version: str, request: Request,
                            runtime: RuntimeDep) -> OipModelMetadata | JSONResponse:
    return _oip_metadata(_oip_bundle(name, version, request, runtime, loaded=True))


def _oip_metadata(status: BundleStatus | JSONResponse) -> OipModelMetadata | JSONResponse:
    if isinstance(status, JSONResponse):
        return status
    model = status.model
    assert model is not None  # _oip_bundle(loaded=True) answers 503 for a bundle without its model
    return OipModelMetadata(name=status.name, versions=[model.version], platform="onnxruntime_onnx",
                            inputs=[{"name": "audio", "datatype": "BYTES", "shape": [1]},
                                    {"name": "transcript", "datatype": "BYTES", "shape": [1]}],
                            outputs=[{"name": "poses", "datatype": "FP32", "shape": [-1, model.pose_dim]}])
