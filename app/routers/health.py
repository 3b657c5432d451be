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

    status: str = Field(
        description="'ok'; 'unavailable' when the store does not answer, 'saturated' when the"
        " heavy queue is full, 'stopping' during a shutdown."
    )
    detail: str | None = Field(None, description="Why not ready.")
    queue: dict[str, int] | None = Field(
        None,
        description="Heavy work: 'running' and 'waiting' calls, 'jobs_queued', 'capacity'"
        " (engine workers + OBSERVA_MAX_QUEUED).",
    )


@router.get("/healthz", response_model=Health, summary="Liveness")
async def healthz() -> Health:
    """The process answers (runs on the event loop, never waits for the engine)."""
    return Health(status="ok")


@router.get(
    "/readyz",
    response_model=Health,
    summary="Readiness: the store is reachable and the heavy queue has room",
    responses={503: {"model": Health, "description": "The store does not answer, or saturated."}},
)
async def readyz(store: StoreDep, request: Request) -> Response:
    """200 when the database answers ``SELECT 1`` and heavy work is admitted, else 503; the
    body says how full the heavy queue is."""
    queue = _queue_state(request)
    try:
        ok = await in_thread(store.ping)
    except Exception as exc:  # noqa: BLE001 - any driver error means "not ready"
        return JSONResponse(
            Health(status="unavailable", detail=type(exc).__name__, queue=queue).model_dump(), 503
        )
    if not ok:
        body = Health(status="unavailable", detail="no answer", queue=queue)
        return JSONResponse(body.model_dump(), 503)
    state = request.app.state
    jobs = getattr(state, "jobs", None)
    if state.runner.lane.draining or (jobs is not None and jobs.draining):
        return JSONResponse(
            Health(status="stopping", detail="shutting down", queue=queue).model_dump(), 503
        )
    if queue["load"] >= queue["capacity"]:
        detail = "the heavy queue is full: heavy requests get 503 with Retry-After"
        return JSONResponse(
            Health(status="saturated", detail=detail, queue=queue).model_dump(), 503
        )
    return JSONResponse(Health(status="ok", queue=queue).model_dump())


def _queue_state(request: Request) -> dict[str, int]:
    state = request.app.state
    settings = state.settings
    jobs = getattr(state, "jobs", None)
    lane = state.runner.lane
    gate = state.admission.gate
    return {
        "running": lane.running,
        "waiting": lane.waiting + (0 if gate is None else gate.waiting),
        "jobs_queued": 0 if jobs is None else jobs.queued,
        "load": state.admission.load(jobs),
        "capacity": settings.engine_workers + settings.max_queued,
    }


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
