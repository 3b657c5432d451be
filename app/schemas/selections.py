"""``/v1/selections``: choose ``count`` measurement poses out of candidates (D/E/A-optimal)."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, Field

from app.schemas.common import (
    EXAMPLE_Q,
    Criterion,
    Indices,
    Noise,
    Parameters,
    Pose,
    PoseId,
    RobotRef,
    with_example,
)

Method = Literal["auto", "greedy", "exchange", "relaxation"]


def _example() -> dict[str, Any]:
    return {
        "robot_id": "seed",
        "candidates": [
            {"id": f"c{i}", "q": list(q), "measure": "pose"} for i, q in enumerate(EXAMPLE_Q)
        ],
        "count": 6,
        "criterion": "D",
        "method": "auto",
        "required": ["c0"],
        "time_limit_s": 10,
        "seed": 1,
    }


class SelectionRequest(RobotRef):
    """Candidate poses, how many to measure, and the optimality criterion."""

    model_config = with_example(_example)

    candidates: list[Pose] = Field(min_length=1, description="The candidate poses (degrees).")
    count: int = Field(ge=1, strict=True, description="Number of poses to select (M).")
    criterion: Criterion = Field(
        "D", description="'D' maximizes logdet (= O1 for fixed M), 'E' σ_L (O3), 'A' trace of C⁻¹."
    )
    method: Method = Field(
        "auto",
        description="'greedy', 'exchange' (Fedorov), 'relaxation' (convex, with bound), 'auto'.",
    )
    required: list[PoseId] = Field(
        default_factory=list, max_length=100_000, description="Candidate ids that must be selected."
    )
    parameters: Parameters
    noise: Noise | None = Field(None, description="Measurement noise (whitens E; mm, degrees).")
    time_limit_s: float | None = Field(
        None,
        gt=0,
        le=86_400,
        allow_inf_nan=False,
        strict=True,
        description="Bound on the selection's work, seconds (capped by OBSERVA_MAX_TIME_LIMIT_S,"
        " which is also the default).",
    )
    seed: int | None = Field(
        None, strict=True, ge=0, le=2**63 - 1, description="Random seed (reproducible)."
    )


class Bound(BaseModel):
    """Certificate: an upper bound on logdet over every selection of ``count`` candidates."""

    logdet_upper: float | None = Field(
        description="Upper bound B on ln det(EᵀE) of any selection (null if not finite)."
    )
    d_efficiency: float | None = Field(
        description="exp((logdet − B)/L): the selection is at least this fraction D-optimal."
    )
    method: str = Field(description="How the bound was obtained ('conic' or 'frank_wolfe').")
    status: str | None = Field(None, description="The relaxation's status.")
    gap: float | None = Field(None, description="logdet_upper − relaxed objective (slack).")
    criterion_bound: float | None = Field(
        None, description="E: upper bound on λ_min; A: lower bound on tr(C); null for D."
    )
    criterion_efficiency: float | None = Field(
        None, description="E/A: the selection's value against that bound, in [0, 1]."
    )


class SelectionResponse(BaseModel):
    """The selected poses and how good they are; stored, read back by id."""

    id: str = Field(description="Id of the stored selection (GET /v1/selections/{id}).")
    selected: list[str] = Field(description="Ids of the selected candidates, in selection order.")
    selected_index: list[int] = Field(description="Their positions in the 'candidates' list.")
    indices: Indices = Field(description="Indices of the selected poses' identified columns.")
    bound: Bound | None = Field(description="Optimality certificate, when one was computed.")
    logdet: float | None = Field(description="ln det(EᵀE) of the selection (null when −∞).")
    parameters: list[str] = Field(description="Identified parameter names, in column order.")
    unidentifiable: list[str] = Field(description="Parameters the candidates cannot identify.")
    criterion: str = Field(description="The criterion used.")
    method: str = Field(description="The method that produced the selection.")
    status: str = Field(description="Engine status, e.g. 'optimal', 'time_limit'.")
    time_limited: bool = Field(description="True when the time limit stopped the search.")
    iterations: int = Field(description="Iterations of the method.")
    elapsed_s: float = Field(description="Engine time, seconds.")
    count: int = Field(description="Poses selected.")
    n_candidates: int = Field(description="Candidates given.")
    warnings: list[str] = Field(description="Anything the client should know.")
    created_at: str = Field(description="When it was stored (ISO 8601, UTC).")
