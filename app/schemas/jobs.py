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
    """How far a job is. ``phase``: queued, started, the engine's phase while it reports one
    (selections: greedy, exchange, bound, guided, restarts, polish, done; calibrations: fit,
    robust, assessment, done), else the operation running, then the final status. Selections
    also give the best criterion so far and the certified bound. Every field is null when
    unknown."""

    model_config = {"extra": "allow"}

    phase: str | None = Field(None, description="What the job is doing.")
    operation: str | None = Field(
        None, description="The engine operation running, e.g. 'selection', 'ordering'."
    )
    fraction: float | None = Field(
        None,
        description=(
            "0..1: the engine's share of its current phase when it knows it (greedy: poses "
            "picked of count; restarts: restarts run), else the share of the time budget spent; "
            "1 when done; null if unknown."
        ),
    )
    budget_fraction: float | None = Field(
        None, description="0..1: share of the call's time budget spent; null without a budget."
    )
    elapsed_s: float | None = Field(
        None, description="Seconds the current engine call has been computing."
    )
    iterations: int | None = Field(None, description="Selections: accepted exchange swaps so far.")
    criterion: str | None = Field(None, description="Selections: 'D', 'E', 'A' or 'I'.")
    best: float | None = Field(
        None,
        description=(
            "Selections: the criterion of the best complete selection so far, in the units of "
            "the result's criterion_value: D ln det(EᵀE) (larger is better), E λ_min(EᵀE) "
            "(larger), A tr((EᵀE)⁻¹) (smaller), I tr(W C) in mm² (smaller); null before the "
            "first complete selection."
        ),
    )
    bound: float | None = Field(
        None,
        description=(
            "Selections: the certified bound on the criterion over every selection of count "
            "poses, once computed (D: upper bound on ln det; E: upper bound on λ_min; A, I: "
            "lower bounds); null before."
        ),
    )
    evaluations: int | None = Field(
        None, description="Calibrations: residual evaluations so far (null otherwise)."
    )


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
