"""``/v1/jobs``: heavy requests run in the background (app.jobs)."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Path, Request

from app.deps import StoreDep
from app.errors import NotFoundError
from app.job_store import JobStore
from app.runner import in_thread
from app.schemas.jobs import Job

router = APIRouter(prefix="/v1/jobs", tags=["jobs"])

JobId = Annotated[str, Path(max_length=64, description="A job's id (from the 202 answer).")]


@router.get("/{job_id}", response_model=Job, summary="Read a job")
async def get_job(job_id: JobId, store: StoreDep) -> dict[str, Any]:
    """Status, progress, and when done the result (or when failed the error). A job of another
    workspace is a 404."""
    job = await in_thread(JobStore(store).get, job_id, store.workspace)
    if job is None:
        raise NotFoundError(f"no job with id {job_id!r}")
    return job


@router.delete("/{job_id}", response_model=Job, summary="Cancel a job")
async def cancel_job(job_id: JobId, request: Request, store: StoreDep) -> dict[str, Any]:
    """Cancel: a queued job never starts, a running one stops within a second (its engine
    worker process is killed); a finished job is left as it is. The job afterwards (a job of
    another workspace is a 404, and is left as it is)."""
    own = await in_thread(JobStore(store).get, job_id, store.workspace)
    job = None if own is None else await request.app.state.jobs.cancel(job_id)
    if job is None:
        raise NotFoundError(f"no job with id {job_id!r}")
    return job
