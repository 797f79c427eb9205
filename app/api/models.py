"""GET /v1/models and /v1/models/{name}: the bundles of the store, served or not, and why."""

from __future__ import annotations

from fastapi import APIRouter
from fastapi.responses import PlainTextResponse

from app.api.deps import Authorized, StoreDep
from app.api.schemas import ModelDetail, ModelList, problem_responses
from app.errors import ModelNotFound, shortened
from app.motion.bvh import Motion, write_bvh

router = APIRouter(prefix="/v1", tags=["models"], dependencies=[Authorized])


@router.get("/models", operation_id="listModels", summary="List model bundles", response_model=ModelList,
            responses=problem_responses(401))
async def list_models(store: StoreDep) -> ModelList:
    """Every bundle in the store with its state; failed ones carry the reason."""
    return ModelList(default=store.default, models=[s.summary() for s in store.bundles.values()])


@router.get("/models/{name}", operation_id="getModel", summary="One model bundle", response_model=ModelDetail,
            responses=problem_responses(401, 404))
async def get_model(name: str, store: StoreDep) -> ModelDetail:
    """A bundle's summary and its full manifest."""
    status = store.bundles.get(name)
    if status is None:
        known = ", ".join(store.bundles) or "none"
        raise ModelNotFound(f"There is no model {shortened(name)!r}; available: {known}.")
    manifest = status.model.manifest if status.model is not None else None
    return ModelDetail(**status.summary(), manifest=manifest)


@router.get("/models/{name}/skeleton.bvh", operation_id="getModelSkeleton", summary="A bundle's skeleton",
            response_class=PlainTextResponse, responses={
                200: {"content": {"text/plain": {"schema": {"type": "string", "description": "BVH, one frame."}}}},
                **problem_responses(401, 404, 503)})
async def get_model_skeleton(name: str, store: StoreDep) -> PlainTextResponse:
    """The skeleton the bundle's motion is written on (hierarchy, offsets, channel orders) as a one-frame BVH:
    what a client needs to apply the rotations of format=json, jsonl, sse or a live session to bones. Its frame
    is the template's: the values every BVH of the bundle gives the channels the model does not drive (its
    driven joints hold the training data's mean pose, not zeros); its frame time is the model's."""
    model = store.get(name)  # 404 for an unknown bundle, 503 while it loads
    template = model.template
    one = Motion(skeleton=template.skeleton, frame_time=1.0 / model.fps, values=template.values[:1])
    return PlainTextResponse(write_bvh(one))
