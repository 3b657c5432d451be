"""``/v1/calibrations``: estimate the geometric parameters from measurements."""

from __future__ import annotations

from collections.abc import Sequence
from functools import lru_cache
from typing import Annotated, Any, Literal

from pydantic import BaseModel, Field

from app.responses import finite_or_none, floats
from app.schemas.common import (
    Indices,
    Integral,
    Measure,
    Noise,
    Number,
    Parameters,
    PoseId,
    Robot,
    RobotRef,
    RobustLoss,
    Strict,
    with_example,
)
from app.schemas.limits import AllowOutsideLimits
from app.schemas.observability import Dependency, ObservabilityResponse
from core.estimation import DEFAULT_ROBUST, CalibrationResult
from core.robot import RobotModel
from core.validation import ValidationReport
from core.verdict import Verdict as CoreVerdict

Robust = RobustLoss


@lru_cache(maxsize=1)
def _example() -> dict[str, Any]:
    """Forty simulated jig readings (x, y, z cycled) of the seed's 'real' robot, noise-free."""
    import numpy as np

    from core.kinematics import tcp_positions
    from core.robot import load_example

    real = load_example("seed", "real")
    rng = np.random.default_rng(7)
    limits = real.joint_limits_deg()
    q = np.round(rng.uniform(limits[:, 0], limits[:, 1], size=(40, real.n_joints)), 2)
    p = tcp_positions(real, q)
    measurements = []
    for i in range(q.shape[0]):
        axis = i % 3
        measurements.append(
            {
                "id": f"m{i}",
                "q": q[i].tolist(),
                "measure": "xyz"[axis],
                "value": round(float(p[i, axis]), 4),
            }
        )
    return {
        "robot_id": "seed",
        "measurements": measurements,
        "robust": "cauchy",
        "noise": {"position_mm": 0.02, "orientation_deg": 0.01},
    }


class Measurement(Strict):
    """One measurement: joint readings, what was measured, and the measured value."""

    id: PoseId | None = Field(None, description="Measurement id (default: its index).")
    q: list[Number] = Field(
        min_length=1, max_length=32, description="Joint readings, degrees (mm if prismatic)."
    )
    measure: Measure = Field(
        "position", description="'pose', 'position', or one TCP coordinate 'x' | 'y' | 'z'."
    )
    value: Number | list[Number] = Field(
        description="Measured TCP value in the base frame: a number (mm) for x/y/z; [x, y, z] mm"
        " for 'position'; [x, y, z mm, rx, ry, rz degrees] for 'pose'.",
    )
    payload_kg: Number | None = Field(
        None, ge=0, description="Payload carried at this measurement, kg (default 0)."
    )
    payload_com_mm: list[Number] | None = Field(
        None,
        min_length=3,
        max_length=3,
        description="The payload's centre of mass in the tool frame [x, y, z] mm (default the"
        " TCP).",
    )


class CalibrationRequest(RobotRef):
    """The nominal robot and the measurements taken at known joint readings."""

    model_config = with_example(_example)

    measurements: list[Measurement] = Field(min_length=1, description="The measurements.")
    parameters: Parameters
    robust: Robust = Field(
        DEFAULT_ROBUST,
        description="Loss: 'cauchy' (default: robust, f_scale 2.385 σ with σ the given noise or"
        " the inliers' MAD; gross errors are flagged in 'outliers'), 'huber', or 'none' (plain"
        " least squares).",
    )
    noise: Noise | None = Field(
        None, description="Measurement noise σ (mm, degrees): row weights and known σ."
    )
    validation: list[Measurement] | None = Field(
        None, description="Held-out measurements; gives 'validation_rms_mm'."
    )
    holdout: float | None = Field(
        None,
        gt=0,
        lt=1,
        allow_inf_nan=False,
        description="Fraction of 'measurements' held out (seeded by 'seed') as validation "
        "instead of 'validation'.",
    )
    folds: int | None = Field(
        5,
        ge=2,
        le=20,
        description="k of the k-fold cross-validation reported when neither 'validation' nor "
        "'holdout' is given; null: none.",
    )
    seed: Annotated[int, Integral] = Field(
        0, strict=True, ge=0, le=2**32 - 1, description="Seed of 'holdout' and 'folds'."
    )
    criterion: Literal["bic", "aic", "rank"] = Field(
        "bic",
        description="Criterion deciding changes of the default parameter set: 'bic', 'aic', or "
        "'rank' (every identifiable addition, the earlier behaviour).",
    )
    drop: bool = Field(
        False, description="Also drop parameters the criterion finds not worth estimating."
    )
    max_iterations: int = Field(100, ge=1, le=10_000, description="Residual evaluations per fit.")
    allow_outside_limits: AllowOutsideLimits = False
    compliance: bool = Field(
        False,
        description="Also estimate the joint compliances j{i}.compliance (µrad per N·m) the"
        " measurements identify; needs measurements with 'payload_kg'.",
    )
    time_limit_s: float | None = Field(
        None,
        gt=0,
        le=86_400,
        allow_inf_nan=False,
        description="Stop the calibration after this many seconds (422 naming time_limit_s);"
        " default and upper bound OBSERVA_MAX_TIME_LIMIT_S.",
    )
    name: str | None = Field(
        None, max_length=200, description="Name of the calibrated model (default: nominal's)."
    )


class Estimate(BaseModel):
    """One estimated parameter (mm, degrees for angles, µrad/(N·m) for compliances)."""

    name: str = Field(description="Parameter name, e.g. 'j2.a' or 'j2.compliance'.")
    nominal: float = Field(description="Nominal value, mm, degrees or µrad/(N·m).")
    estimate: float = Field(description="Estimated value, mm, degrees or µrad/(N·m).")
    std: float | None = Field(
        description="Standard error, mm, degrees or µrad/(N·m) (null if undefined)."
    )


class Residual(BaseModel):
    """Per measurement: position residual norms before and after, mm."""

    id: str = Field(description="Measurement id.")
    measure: str = Field(description="Its kind.")
    before_mm: float | None = Field(description="|model − measured| with the nominal model, mm.")
    after_mm: float | None = Field(description="The same with the calibrated model, mm.")
    orientation_before_deg: float | None = Field(
        None, description="Orientation error angle with the nominal model, degrees ('pose')."
    )
    orientation_after_deg: float | None = Field(
        None, description="The same with the calibrated model, degrees ('pose')."
    )
    outlier: bool = Field(False, description="Flagged as an outlier by the robust loss.")
    after_xyz_mm: list[float | None] | None = Field(
        None,
        description="Signed calibrated-model − measured residual along base x, y, z, mm (null"
        " for an axis the measurement does not measure).",
    )
    line: int | None = Field(None, description="Its line in the uploaded CSV file (uploads).")


class Check(BaseModel):
    """One named check of the verdict."""

    name: str = Field(description="e.g. 'chi2', 'conditioning', 'validation'.")
    severity: Literal["pass", "note", "minor", "major", "fatal"] = Field(
        description="'pass'/'note' keep 'good'; 'minor' → acceptable; 'major' → suspect; "
        "'fatal' → failed."
    )
    value: float | None = Field(description="The figure checked (null if none).")
    threshold: float | None = Field(description="Its threshold (null if none).")
    reason: str = Field(description="What it means, in words.")


class Verdict(BaseModel):
    """Is the calibration good? The worst check decides."""

    grade: Literal["good", "acceptable", "suspect", "failed"] = Field(description="The grade.")
    reasons: list[str] = Field(description="One sentence per check, worst first.")
    checks: list[Check] = Field(description="The checks.")

    @classmethod
    def from_core(cls, verdict: CoreVerdict) -> Verdict:
        """The schema of a :class:`core.verdict.Verdict`."""
        return cls(
            grade=verdict.grade,
            reasons=list(verdict.reasons),
            checks=[
                Check(
                    name=c.name,
                    severity=c.severity,
                    value=None if c.value is None else finite_or_none(c.value),
                    threshold=None if c.threshold is None else finite_or_none(c.threshold),
                    reason=c.reason,
                )
                for c in verdict.checks
            ],
        )


class Finding(BaseModel):
    """A misconfiguration detector that fired."""

    code: str = Field(
        description="'joint_radians', 'joints_swapped', 'joint_sign', 'metres', "
        "'measure_mismatch', 'base_not_estimated', 'too_few_measurements' or "
        "'implausible_change'."
    )
    message: str = Field(description="What looks wrong and what to check.")
    evidence: float | None = Field(description="The figure behind it (χ² improvement, …).")


class ValidationFigures(BaseModel):
    """Position errors on measurements the fit did not use, mm."""

    source: Literal["validation", "holdout", "cross_validation"] = Field(
        description="'validation' measurements, a 'holdout' part, or k-fold cross-validation."
    )
    n_measurements: int = Field(description="Measurements the figures are over.")
    rms_before_mm: float | None = Field(description="RMS with the nominal model, mm.")
    rms_after_mm: float | None = Field(description="RMS with the calibrated model, mm.")
    max_before_mm: float | None = Field(description="Largest with the nominal model, mm.")
    max_after_mm: float | None = Field(description="Largest with the calibrated model, mm.")
    folds: int = Field(description="k of the cross-validation (1 otherwise).")
    fold_rms_mm: list[float | None] = Field(description="RMS after per fold (CV only), mm.")

    @classmethod
    def from_core(cls, report: ValidationReport) -> ValidationFigures:
        """The schema of a :class:`core.validation.ValidationReport`."""
        return cls(
            source=report.source,
            n_measurements=int(report.n_measurements),
            rms_before_mm=finite_or_none(report.rms_before_mm),
            rms_after_mm=finite_or_none(report.rms_after_mm),
            max_before_mm=finite_or_none(report.max_before_mm),
            max_after_mm=finite_or_none(report.max_after_mm),
            folds=int(report.folds),
            fold_rms_mm=[finite_or_none(v) for v in report.fold_rms_mm],
        )


class SelectionTrial(BaseModel):
    """One parameter set tried by the model selection."""

    action: Literal["start", "grow", "drop"] = Field(description="What was tried.")
    changed: list[str] = Field(description="Parameters of the start, or added / dropped.")
    n_parameters: int = Field(description="Size of the set tried.")
    criterion: float | None = Field(description="Its information criterion (lower is better).")
    converged: bool = Field(description="Its fit converged.")
    accepted: bool = Field(description="Kept.")


class CalibrationResponse(BaseModel):
    """The calibrated model and how it was reached; stored, read back by id."""

    id: str = Field(description="Id of the stored calibration (GET /v1/calibrations/{id}).")
    created_at: str = Field(description="When it was stored (ISO 8601, UTC).")
    robot: Robot = Field(description="The calibrated model (same shape as the input robot).")
    robot_id: str | None = Field(
        description="Id under which the calibrated model is stored as a robot ('cal-<id>');"
        " null when it did not converge or does not fit the measurements (see 'warnings')."
    )
    nominal: Robot = Field(description="The nominal model that was calibrated.")
    nominal_robot_id: str | None = Field(description="Its id, when given by robot_id.")
    estimates: list[Estimate] = Field(description="Estimated parameters, in column order.")
    parameters: list[str] = Field(description="Estimated parameter names.")
    unidentifiable: list[str] = Field(description="Parameters not identifiable (kept nominal).")
    dependencies: list[Dependency] = Field(description="How each unidentifiable one depends.")
    correlation: list[list[float | None]] = Field(description="Correlation of the estimates.")
    indices: Indices | None = Field(
        description="Observability indices of the measured set for the estimated parameters."
    )
    predicted_rms_mm: float | None = Field(
        description="Cramér–Rao RMS TCP error over the measured poses, mm (when noise given)."
    )
    residuals: list[Residual] = Field(description="Per-measurement residuals, request order.")
    rms_before_mm: float = Field(description="RMS position residual with the nominal model, mm.")
    rms_after_mm: float = Field(description="RMS position residual with the calibrated model, mm.")
    max_before_mm: float = Field(description="Largest residual with the nominal model, mm.")
    max_after_mm: float = Field(description="Largest residual with the calibrated model, mm.")
    rms_after_inliers_mm: float | None = Field(description="RMS after, outliers left out, mm.")
    validation_rms_mm: float | None = Field(description="RMS on 'validation', calibrated, mm.")
    validation_rms_before_mm: float | None = Field(description="RMS on 'validation', nominal, mm.")
    outliers: list[str] = Field(description="Ids of measurements flagged as outliers.")
    n_measurements: int = Field(description="Measurements used.")
    robust: str = Field(description="The loss used.")
    sigma_scale: float | None = Field(description="Noise scale s of the statistics.")
    reduced_chi2: float | None = Field(description="Σ r_w²/(m − L) (≈ 1 when σ and model fit).")
    iterations: int = Field(description="Jacobian evaluations over all fits.")
    converged: bool = Field(description="Every fit met its tolerance (status 'converged').")
    status: str = Field(
        description="'converged', or 'iteration_limit' when a fit used up 'max_iterations'"
        " (calibrations stored before 0.2 may say 'max_iterations')."
    )
    message: str = Field(description="What happened, in words.")
    elapsed_s: float = Field(description="Engine time, seconds.")
    warnings: list[str] = Field(
        description="Anything the client should know; misconfiguration findings first."
    )
    verdict: Verdict | None = Field(
        None, description="Good / acceptable / suspect / failed, with reasons."
    )
    findings: list[Finding] = Field(
        default_factory=list, description="Misconfiguration detectors that fired."
    )
    validation: ValidationFigures | None = Field(
        None, description="Held-out figures: validation set, holdout part or k-fold CV."
    )
    model_selection: list[SelectionTrial] = Field(
        default_factory=list, description="Parameter sets tried (default set only)."
    )

    @classmethod
    def from_result(
        cls,
        result: CalibrationResult,
        *,
        id: str,
        created_at: str,
        robot: dict[str, Any],
        robot_id: str | None,
        nominal: RobotModel,
        nominal_robot_id: str | None,
        ids: Sequence[str],
        kinds: Sequence[str],
        robust: str,
        analysis: ObservabilityResponse | None,
        notes: Sequence[str] = (),
        residual_xyz_mm: Any = None,
        lines: Sequence[int] | None = None,
    ) -> CalibrationResponse:
        """The response of a core :class:`core.estimation.CalibrationResult`: ``robot`` the
        calibrated model as stored under ``robot_id``, ``ids``/``kinds`` of the measurements in
        request order, ``analysis`` the observability of the measured set (or None), ``notes``
        extra warnings, ``residual_xyz_mm`` (N, 3) the signed residuals along x, y, z (NaN where
        not measured), ``lines`` the file line of each measurement (uploads). Non-finite numbers
        become null (app.responses)."""
        outliers = {int(i) for i in result.outliers}
        before, after = floats(result.residuals_before), floats(result.residuals_after)
        o_before = floats(result.orientation_before_deg)
        o_after = floats(result.orientation_after_deg)
        xyz = None if residual_xyz_mm is None else floats(residual_xyz_mm)
        return cls(
            id=id,
            created_at=created_at,
            robot=Robot.model_validate(robot),
            robot_id=robot_id,
            nominal=Robot.model_validate(nominal.to_dict()),
            nominal_robot_id=nominal_robot_id,
            estimates=[
                Estimate(
                    name=e.name,
                    nominal=float(e.nominal),
                    estimate=float(e.estimate),
                    std=finite_or_none(e.std),
                )
                for e in result.estimates
            ],
            parameters=list(result.parameters),
            unidentifiable=list(result.unidentifiable),
            dependencies=[Dependency.from_core(d) for d in result.dependencies],
            correlation=floats(result.correlation),
            indices=None if analysis is None else analysis.indices,
            predicted_rms_mm=None if analysis is None else analysis.predicted_rms_mm,
            residuals=[
                Residual(
                    id=ids[i],
                    measure=str(kinds[i]),
                    before_mm=before[i],
                    after_mm=after[i],
                    orientation_before_deg=o_before[i],
                    orientation_after_deg=o_after[i],
                    outlier=i in outliers,
                    after_xyz_mm=None if xyz is None else xyz[i],
                    line=None if lines is None else int(lines[i]),
                )
                for i in range(len(ids))
            ],
            rms_before_mm=float(result.rms_before_mm),
            rms_after_mm=float(result.rms_after_mm),
            max_before_mm=float(result.max_before_mm),
            max_after_mm=float(result.max_after_mm),
            rms_after_inliers_mm=finite_or_none(result.rms_after_inliers_mm),
            validation_rms_mm=finite_or_none(result.validation_rms_mm),
            validation_rms_before_mm=finite_or_none(result.validation_rms_before_mm),
            outliers=[ids[i] for i in sorted(outliers)],
            n_measurements=len(ids),
            robust=robust,
            sigma_scale=finite_or_none(result.sigma_scale),
            reduced_chi2=finite_or_none(result.reduced_chi2),
            iterations=int(result.iterations),
            converged=result.converged,
            status=result.status,
            message=result.message,
            elapsed_s=float(result.elapsed_s),
            warnings=[*result.warnings, *notes],
            verdict=None if result.verdict is None else Verdict.from_core(result.verdict),
            findings=[
                Finding(code=f.code, message=f.message, evidence=finite_or_none(f.evidence))
                for f in result.findings
            ],
            validation=None
            if result.validation_report is None
            else ValidationFigures.from_core(result.validation_report),
            model_selection=[]
            if result.selection is None
            else [
                SelectionTrial(
                    action=t.action,
                    changed=list(t.changed),
                    n_parameters=int(t.n_parameters),
                    criterion=finite_or_none(t.criterion),
                    converged=bool(t.converged),
                    accepted=bool(t.accepted),
                )
                for t in result.selection.trials
            ],
        )
