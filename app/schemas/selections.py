"""``/v1/selections``: choose measurement poses out of candidates (D/E/A/I-optimal)."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from pydantic import BaseModel, Field, model_validator

from app.convert import finite_or_none, indices_out
from app.schemas.cell import CellFields, MeasuringOrder, OrderOptions, Rejected
from app.schemas.common import (
    EXAMPLE_Q,
    Identifier,
    Indices,
    Noise,
    Parameters,
    PayloadKg,
    Pose,
    PoseId,
    RobotRef,
    with_example,
)
from app.schemas.limits import AllowOutsideLimits
from app.schemas.task_space import AccuracyMapOut, RefinementOut, Work
from core.vocabulary import Criterion, Method, Status

if TYPE_CHECKING:
    from core.selection import Bound as CoreBound
    from core.selection import SelectionResult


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


class Candidate(Pose):
    """A candidate pose, optionally with the payload(s) it is to be measured with."""

    payload_kg: PayloadKg | list[PayloadKg] | None = Field(
        None,
        description="Payload at the TCP while measuring, kg (default 0), or a list of payloads"
        " to measure this pose with each (the same length for every candidate): with"
        " 'compliance', poses with informative gravity torques are chosen.",
    )


class SelectionRequest(RobotRef, CellFields):
    """Candidate poses, how many to measure, and the optimality criterion; with ``instrument``,
    ``obstacles`` or ``link_radii_mm``, the candidates are re-checked first and only measurable
    ones are selected; with ``order``, the selection is put in measuring order."""

    model_config = with_example(_example)

    candidates: list[Candidate] = Field(min_length=1, description="The candidate poses (degrees).")
    count: int | None = Field(
        None,
        ge=1,
        strict=True,
        description="Number of poses to select (M); or give 'target_rms_mm' (I).",
    )
    criterion: Criterion = Field(
        "D",
        description="'D' maximizes logdet (= O1 for fixed M), 'E' σ_L (O3), 'A' trace of C⁻¹,"
        " 'I' minimizes the predicted TCP error over the work poses (needs 'work' and 'noise').",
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
    compliance: bool = Field(
        False,
        description="Include the joint compliances j{i}.compliance in the criterion (needs"
        " candidates with 'payload_kg').",
    )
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
        None,
        strict=True,
        ge=0,
        le=2**63 - 1,
        description="Seed of the search's random restarts; null means the default seed 0 (the"
        " same request gives the same answer).",
    )
    order: OrderOptions | None = Field(
        None, description="Order the selected poses for the least joint-space travel time."
    )
    work: Work | None = Field(
        None,
        description="I: where the robot works (joint values or box); D: optional, to report"
        " predicted_rms_mm there.",
    )
    target_rms_mm: float | None = Field(
        None,
        gt=0,
        le=1e6,
        allow_inf_nan=False,
        description="I: instead of 'count', the fewest poses whose predicted RMS over the work"
        " poses is at most this, mm.",
    )
    measured: list[Pose | PoseId] | None = Field(
        None,
        max_length=100_000,
        description="I or D: poses already measured (Pose objects, or ids of candidates): their"
        " information is the prior; the selection adds the next best poses.",
    )
    calibration_id: Identifier | None = Field(
        None,
        description="I or D: the measurements of a stored calibration as poses already measured"
        " (with 'measured', both count).",
    )
    accuracy_map: bool = Field(
        False, description="I: also answer the predicted TCP σ at every work pose."
    )
    refine: bool = Field(
        False,
        description="I: also move the selected poses' joint values locally (±10°, within the"
        " limits) to lower the prediction, and report the gain.",
    )

    @model_validator(mode="after")
    def _count_or_target(self) -> SelectionRequest:
        if self.criterion != "I":
            extra = [
                name
                for name in ("target_rms_mm", "accuracy_map", "refine")
                if getattr(self, name) not in (None, False)
            ]
            if extra:
                raise ValueError(f"'{extra[0]}' goes with criterion 'I'")
            given = [self.measured, self.work, self.calibration_id]
            if self.criterion != "D" and any(v is not None for v in given):
                raise ValueError(
                    "'measured', 'calibration_id' and 'work' go with criterion 'I' or 'D'"
                )
            if self.count is None:
                raise ValueError("'count' is required (the number of poses to select)")
            return self
        if self.work is None:
            raise ValueError("criterion 'I' needs 'work' (the poses where the robot works)")
        if (self.count is None) == (self.target_rms_mm is None):
            raise ValueError("criterion 'I' takes exactly one of 'count' or 'target_rms_mm'")
        if self.method == "relaxation":
            raise ValueError("criterion 'I' runs 'auto', 'greedy' or 'exchange'")
        return self

    allow_outside_limits: AllowOutsideLimits = False


class Bound(BaseModel):
    """Certificate: an upper bound on logdet over every selection of ``count`` candidates."""

    logdet_upper: float | None = Field(
        description="Upper bound B on ln det(EᵀE) of any selection (null if not finite)."
    )
    d_efficiency: float | None = Field(
        description="exp((logdet − B)/L): the selection is at least this fraction D-optimal."
    )
    method: str = Field(
        description="How the bound was obtained: 'conic' (cvxpy + Clarabel) or 'first_order'"
        " (spectral projected gradient, certified by the duality bound)."
    )
    status: Status | None = Field(None, description="How the relaxation ended.")
    gap: float | None = Field(None, description="logdet_upper − relaxed objective (slack).")
    criterion_bound: float | None = Field(
        None, description="E: upper bound on λ_min; A: lower bound on tr(C); null for D."
    )
    criterion_efficiency: float | None = Field(
        None, description="E/A: the selection's value against that bound, in [0, 1]."
    )

    @classmethod
    def from_core(cls, bound: CoreBound) -> Bound:
        """The schema of a core :class:`core.selection.Bound` (non-finite numbers → null)."""

        def opt(value: float | None) -> float | None:
            return None if value is None else finite_or_none(value)

        return cls(
            logdet_upper=opt(bound.logdet_upper),
            d_efficiency=opt(bound.d_efficiency),
            method=bound.method,
            status=bound.status,
            gap=opt(bound.gap),
            criterion_bound=opt(bound.criterion_bound),
            criterion_efficiency=opt(bound.criterion_efficiency),
        )


class SelectionResponse(BaseModel):
    """The selected poses and how good they are; stored, read back by id."""

    id: str = Field(description="Id of the stored selection (GET /v1/selections/{id}).")
    selected: list[str] = Field(description="Ids of the selected candidates, in selection order.")
    selected_index: list[int] = Field(description="Their positions in the 'candidates' list.")
    poses: list[Candidate] = Field(
        default_factory=list,
        description="The selected poses (id, q, measure, and payload_kg when the candidates"
        " carried payloads) in measuring order: a short joint-space path from home (all joints"
        " 0); GET /v1/selections/{id}/plan.csv is this as a CSV to fill in (one row per pose"
        " and payload).",
    )
    indices: Indices = Field(description="Indices of the selected poses' identified columns.")
    bound: Bound | None = Field(description="Optimality certificate, when one was computed.")
    logdet: float | None = Field(description="ln det(EᵀE) of the selection (null when −∞).")
    parameters: list[str] = Field(description="Identified parameter names, in column order.")
    unidentifiable: list[str] = Field(description="Parameters the candidates cannot identify.")
    criterion: Criterion = Field(description="The criterion used.")
    method: Method = Field(description="The method that produced the selection.")
    status: Status = Field(
        description="How the search ended: 'converged' (no exchange improves the selection),"
        " 'time_limit' (the best selection when time_limit_s was reached) or 'iteration_limit'."
    )
    message: str = Field("", description="One sentence saying why the search stopped.")
    time_limited: bool = Field(description="True when the time limit stopped the search.")
    iterations: int = Field(description="Accepted exchange swaps.")
    elapsed_s: float = Field(description="Engine time, seconds.")
    count: int = Field(description="Poses selected.")
    n_candidates: int = Field(description="Candidates given.")
    warnings: list[str] = Field(description="Anything the client should know.")
    rejected: list[Rejected] | None = Field(
        None, description="Candidates the cell cannot measure, with the first failing reason."
    )
    rejected_counts: dict[str, int] | None = Field(
        None, description="Rejected candidates by reason (when the cell was given)."
    )
    order: MeasuringOrder | None = Field(None, description="The measuring order (with 'order').")
    predicted_rms_mm: float | None = Field(
        None,
        description="I (and D with 'work'): predicted RMS TCP error over the work poses after"
        " calibration, mm.",
    )
    predicted_rms_lower_mm: float | None = Field(
        None,
        description="I: certified lower bound on that figure for any selection of 'count' poses.",
    )
    efficiency: float | None = Field(
        None, description="I: predicted_rms_lower_mm / predicted_rms_mm (≤ 1)."
    )
    prior_rms_mm: float | None = Field(
        None, description="I: the same prediction from the measured poses alone (null: none)."
    )
    count_lower: int | None = Field(
        None,
        description="I with target_rms_mm: no selection of fewer poses reaches the target"
        " (certified).",
    )
    n_work_poses: int | None = Field(None, description="I: work poses the prediction is over.")
    accuracy_map: AccuracyMapOut | None = Field(None, description="I: on request.")
    refinement: RefinementOut | None = Field(None, description="I: with 'refine'.")
    created_at: str = Field(description="When it was stored (ISO 8601, UTC).")

    @classmethod
    def from_result(
        cls,
        result: SelectionResult,
        ids: list[str],
        *,
        id: str,
        created_at: str,
        poses: list[Pose] | None = None,
        notes: list[str] | None = None,
    ) -> SelectionResponse:
        """The response of a core ``SelectionResult`` over the candidate ``ids``; ``poses`` the
        selected poses in measuring order, ``notes`` warnings of the service put first."""
        selected = [int(i) for i in result.selected]
        return cls(
            id=id,
            selected=[ids[i] for i in selected],
            selected_index=selected,
            poses=poses or [],
            indices=Indices(**indices_out(result.indices)),
            bound=None if result.bound is None else Bound.from_core(result.bound),
            logdet=finite_or_none(result.logdet),
            parameters=list(result.parameters),
            unidentifiable=list(result.unidentifiable),
            criterion=result.criterion,
            method=result.method,
            status=result.status,
            message=result.message,
            time_limited=result.time_limited,
            iterations=int(result.iterations),
            elapsed_s=float(result.elapsed_s),
            count=len(selected),
            n_candidates=len(ids),
            warnings=[*(notes or []), *result.warnings],
            created_at=created_at,
        )
