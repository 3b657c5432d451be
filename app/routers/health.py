"""``/healthz`` (liveness), ``/readyz`` (the store answers), ``/metrics`` (Prometheus text)."""

from __future__ import annotations

from fastapi import APIRouter, Request, Response
from fastapi.responses import JSONResponse
from prometheus_client import CONTENT_TYPE_LATEST, generate_latest
from pydantic import BaseModel, Field

from app.deps import StoreDep
from app.runner import in_thread

router = APIRouter(tags=["health"])


class Health(BaseModel):
    """Liveness or readiness."""

    status: str = Field(description="'ok', or 'unavailable' when the store does not answer.")
    detail: str | None = Field(None, description="Why not ready.")


@router.get("/healthz", response_model=Health, summary="Liveness")
async def healthz() -> Health:
    """The process answers (runs on the event loop, never waits for the engine)."""
    return Health(status="ok")


@router.get(
    "/readyz",
    response_model=Health,
    summary="Readiness: the store is reachable",
    responses={503: {"model": Health, "description": "The store does not answer."}},
)
async def readyz(store: StoreDep) -> Response:
    """200 when the database answers ``SELECT 1``, else 503."""
    try:
        ok = await in_thread(store.ping)
    except Exception as exc:  # noqa: BLE001 - any driver error means "not ready"
        return JSONResponse(
            Health(status="unavailable", detail=type(exc).__name__).model_dump(), 503
        )
    if not ok:
        return JSONResponse(Health(status="unavailable", detail="no answer").model_dump(), 503)
    return JSONResponse(Health(status="ok").model_dump())


@router.get(
    "/metrics",
    summary="Prometheus metrics",
    response_class=Response,
    responses={200: {"content": {"text/plain": {}}, "description": "Prometheus text format."}},
)
async def metrics(request: Request) -> Response:
    """Request counts and latencies by route; engine durations by operation."""
    data = generate_latest(request.app.state.metrics.registry)
    return Response(data, media_type=CONTENT_TYPE_LATEST)
