"""Shapes of ``/v1/jobs`` (API.md "Jobs")."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, Field

JobState = Literal["queued", "running", "done", "failed", "cancelled"]


class JobAccepted(BaseModel):
    """The 202 answer to a heavy POST sent with ``Prefer: respond-async``."""

    id: str = Field(description="The job's id.")
    status: JobState = Field(description="'queued'.")
    location: str = Field(description="Where to read the job: /v1/jobs/{id} (also `Location`).")


class JobProgress(BaseModel):
    """How far a job is: ``phase`` (queued, started, the engine operation running, or the final
    status) and, while the engine runs with a time budget, the ``fraction`` of it spent."""

    model_config = {"extra": "allow"}

    phase: str | None = Field(None, description="What the job is doing.")
    fraction: float | None = Field(
        None, description="0..1: share of the time budget spent (1 when done); null if unknown."
    )
    elapsed_s: float | None = Field(None, description="Seconds the engine has been computing.")


class Job(BaseModel):
    """A job: its state, progress and outcome."""

    id: str = Field(description="The job's id.")
    operation: str = Field(description="The route it runs, e.g. 'selections'.")
    status: JobState = Field(description="queued, running, done, failed or cancelled.")
    progress: JobProgress = Field(description="How far it is.")
    result: Any = Field(
        None, description="When done: the response body the synchronous call would have given."
    )
    result_url: str | None = Field(
        None, description="When done: the stored result, e.g. /v1/selections/{id}."
    )
    error: dict[str, Any] | None = Field(
        None, description="When failed: {'status_code', 'detail'} of the error answer."
    )
    created_at: str | None = Field(None, description="When it was accepted (ISO 8601, UTC).")
    started_at: str | None = Field(None, description="When it started running.")
    finished_at: str | None = Field(None, description="When it ended.")
