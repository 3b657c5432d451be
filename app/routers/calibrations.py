"""``/v1/calibrations``: calibrate from measurements (JSON body or CSV upload); stored, readable
by id, with an HTML report."""

from __future__ import annotations

import difflib
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import Annotated, Any

import numpy as np
from fastapi import APIRouter, File, Form, Path, Query, Request, UploadFile
from fastapi.responses import HTMLResponse

from app.analysis import observability
from app.body import offloaded_body
from app.convert import (
    check_count,
    check_joint_counts,
    core_noise,
    parameter_names,
    unique_ids,
)
from app.db import Store, result_id
from app.deps import RunnerDep, SettingsDep, StoreDep, resolve_robot
from app.errors import InputError, NotFoundError, at
from app.limits import checked_poses
from app.responses import finite_json
from app.runner import EngineRunner, engine_progress_callback, in_thread
from app.schemas.calibrations import CalibrationRequest, CalibrationResponse, Measurement, Robust
from app.schemas.common import IDENTIFIER_PATTERN, Noise, RobotRef, StoredList
from app.schemas.observability import ObservabilityResponse
from core.errors import InputError as CoreInputError
from core.estimation import DEFAULT_ROBUST, CalibrationResult, calibrate
from core.measurement_io import parse_measurement_table
from core.measurement_set import MeasurementSet
from core.measurements import Noise as CoreNoise
from core.model_selection import Criterion
from core.residual_structure import signed_position_residuals
from core.robot import RobotModel
from core.validation import holdout_mask
from core.verdict import Verdict, what_to_check

router = APIRouter(prefix="/v1/calibrations", tags=["calibrations"])

ResultId = Annotated[str, Path(max_length=64, description="A stored calibration's id.")]


@dataclass(frozen=True)
class Job:
    """A calibration to run: the nominal model, the measurements and the options."""

    nominal: RobotModel
    nominal_robot_id: str | None
    measurements: MeasurementSet
    ids: list[str]
    validation: MeasurementSet | None
    parameters: list[str] | None
    noise: CoreNoise | None
    robust: str
    max_iterations: int
    name: str | None
    warnings: tuple[str, ...] = ()
    lines: tuple[int, ...] | None = None
    time_limit_s: float | None = None
    holdout: float | None = None
    folds: int | None = None
    seed: int = 0
    criterion: Criterion = "bic"
    drop: bool = False
    compliance: bool = False

    def fitted(self) -> np.ndarray:
        """Indices of the measurements the core fits (all but a holdout part)."""
        n = len(self.ids)
        if self.holdout is None:
            return np.arange(n)
        return np.flatnonzero(~holdout_mask(n, self.holdout, self.seed))


def measurement_set(
    model: RobotModel, items: list[Measurement], where: str, allow_outside_limits: bool = False
) -> tuple[MeasurementSet, list[str], list[str]]:
    """The core MeasurementSet of request measurements, their ids (default: index) and the
    unit warnings (422 for a pose outside the joint limits unless allowed)."""
    check_joint_counts(model, [m.q for m in items], ("body", where), "q")
    ids = unique_ids([m.id for m in items], where, "measurement")
    with at():
        ms = MeasurementSet.from_lists(
            [m.q for m in items],
            [m.measure for m in items],
            [m.value for m in items],
            where,
            payload_kg=[m.payload_kg for m in items],
            payload_com_mm=[m.payload_com_mm for m in items],
        )
    warnings = checked_poses(model, ms.q_deg, ids, where, allow_outside_limits)
    return ms, ids, warnings


def _compute(
    job: Job, progress: Any = None
) -> tuple[CalibrationResult, ObservabilityResponse | None, str | None]:
    """Calibrate, then the observability of the measured set for the estimated parameters
    (``progress``: :func:`core.estimation.calibrate`'s, e.g. app.workers.engine_progress)."""
    result = calibrate(
        job.nominal,
        job.measurements,
        parameters=job.parameters,
        noise=job.noise,
        robust=job.robust,
        validation=job.validation,
        max_iterations=job.max_iterations,
        criterion=job.criterion,
        drop=job.drop,
        holdout=job.holdout,
        folds=None if job.validation is not None or job.holdout is not None else job.folds,
        seed=job.seed,
        compliance=job.compliance,
        progress=progress,
    )
    analysis, note = None, None
    fitted = job.measurements.subset(job.fitted())
    try:
        analysis = observability(
            result.model,
            fitted.q_deg,
            fitted.kinds,
            list(result.parameters),
            job.noise,
            payload_kg=fitted.payload_kg if fitted.has_payload else None,
            payload_com_mm=fitted.payload_com_mm if fitted.has_payload else None,
        )
    except CoreInputError as exc:  # stated in the result, never hidden
        note = f"indices of the measured set not computed: {exc}"
    return result, analysis, note


async def run_job(
    job: Job, request: dict[str, Any], store: Store, runner: EngineRunner
) -> CalibrationResponse:
    """Calibrate, store the calibrated robot and the result (committed), return the response."""
    with at():
        result, analysis, note = await runner.run_limited(
            "calibration", job.time_limit_s, _compute, job, progress=engine_progress_callback()
        )
    robot = result.model.to_dict()
    robot["name"] = job.name if job.name is not None else f"{job.nominal.name} (calibrated)"
    calibration_id = result_id()
    notes = [*job.warnings, *(() if note is None else (note,))]
    fitted = job.fitted()  # a holdout part is not fitted
    verdict = result.verdict
    advice = None if verdict is None else what_to_check(verdict)
    if advice is not None:
        notes.append(advice)
    robot_id: str | None = f"cal-{calibration_id}"
    if result.converged and (verdict is None or verdict.usable):
        await in_thread(store.ensure_robot, robot_id, robot, "calibration")
    else:
        robot_id = None  # the one judge (core.verdict) says the model is not for use
        why = (
            "did not converge"
            if not result.converged
            else "is graded failed (" + "; ".join(_fatal(verdict)) + ")"
        )
        notes.append(
            f"the calibrated model {why}: it is not stored as a robot (no robot_id); fix the"
            " set-up and calibrate again"
        )
    response = CalibrationResponse.from_result(
        result,
        id=calibration_id,
        created_at=datetime.now(UTC).isoformat(),
        robot=robot,
        robot_id=robot_id,
        nominal=job.nominal,
        nominal_robot_id=job.nominal_robot_id,
        ids=[job.ids[i] for i in fitted],
        kinds=[str(job.measurements.kinds[i]) for i in fitted],
        robust=job.robust,
        analysis=analysis,
        notes=notes,
        residual_xyz_mm=signed_position_residuals(result.model, job.measurements.subset(fitted)),
        lines=None if job.lines is None else [job.lines[i] for i in fitted],
    )
    stored = finite_json(response.model_dump(mode="json"))
    await in_thread(store.put_result, "calibration", calibration_id, request, stored)
    return response


def _fatal(verdict: Verdict | None) -> list[str]:
    """The names of the checks that failed the calibration."""
    return [] if verdict is None else [c.name for c in verdict.checks if c.severity == "fatal"]


def _limit(asked: float | None, most: float) -> float:
    """A calibration's time limit: the asked one, at most (and by default) ``most``."""
    return min(asked or most, most)


@router.post("", response_model=CalibrationResponse, summary="Calibrate (JSON body)")
@offloaded_body
async def create_calibration(
    body: CalibrationRequest, store: StoreDep, runner: RunnerDep, settings: SettingsDep
) -> CalibrationResponse:
    """Estimate the parameters from measurements; the result and the calibrated robot are
    stored (committed) before the response returns."""
    check_count(
        len(body.measurements), settings.max_candidates, ("body", "measurements"), "measurements"
    )
    if body.validation is not None:
        check_count(
            len(body.validation), settings.max_candidates, ("body", "validation"), "measurements"
        )
    model = await resolve_robot(body, store)
    allow = body.allow_outside_limits
    ms, ids, unit_warnings = measurement_set(model, body.measurements, "measurements", allow)
    validation = None
    if body.validation:
        validation = measurement_set(model, body.validation, "validation", allow)[0]
    job = Job(
        nominal=model,
        nominal_robot_id=body.robot_id,
        measurements=ms,
        ids=ids,
        validation=validation,
        parameters=parameter_names(model, body.parameters, body.compliance),
        noise=core_noise(body.noise),
        robust=body.robust,
        max_iterations=body.max_iterations,
        name=body.name,
        warnings=tuple(unit_warnings),
        time_limit_s=_limit(body.time_limit_s, settings.max_time_limit_s),
        holdout=body.holdout,
        folds=body.folds,
        seed=body.seed,
        criterion=body.criterion,
        drop=body.drop,
        compliance=body.compliance,
    )
    request = await in_thread(body.model_dump, mode="json", exclude_none=True)
    return await run_job(job, request, store, runner)


async def refuse_unknown_form_fields(request: Request) -> None:
    """422 naming every form field the route does not declare (as JSON bodies refuse extra keys):
    a mistyped option (``noise_mm`` for ``noise_position_mm``) must not be dropped silently."""
    declared = [p.alias for p in request.scope["route"].dependant.body_params]
    form = await request.form()  # parsed already for the declared fields; cached by Starlette
    unknown = sorted(set(form.keys()) - set(declared))
    if not unknown:
        return
    hints = []
    for name in unknown:
        close = difflib.get_close_matches(name, declared, n=1, cutoff=0.5)
        hints.append(f"{name!r}" + (f" (did you mean {close[0]!r}?)" if close else ""))
    raise InputError(
        ("body", unknown[0]),
        f"unknown form field{'s' if len(unknown) > 1 else ''} {', '.join(hints)}; this upload"
        f" takes {', '.join(declared)}",
    )


@router.post(
    "/csv",
    response_model=CalibrationResponse,
    summary="Calibrate (CSV file upload)",
)
async def create_calibration_csv(
    request: Request,
    store: StoreDep,
    runner: RunnerDep,
    settings: SettingsDep,
    file: Annotated[
        UploadFile,
        File(
            description="Measurements as CSV (UTF-8), header"
            " 'q1,...,qn,measure,value1,...,value6' (core.measurement_io): joint readings in"
            " degrees; value1 the coordinate for x/y/z, value1..3 x, y, z mm for 'position',"
            " value1..6 x, y, z mm, rx, ry, rz degrees for 'pose'; unused cells empty;"
            " optional 'payload_kg' (kg carried at that measurement, for 'compliance')."
            " An optional 'id' column names the measurements (a selection's plan.csv has it);"
            " without it the ids are the row indices '0', '1', ..."
        ),
    ],
    robot_id: Annotated[
        str,
        Form(
            min_length=1,
            max_length=64,
            pattern=IDENTIFIER_PATTERN,
            description="Id of the stored nominal robot.",
        ),
    ],
    parameters: Annotated[
        str | None,
        Form(max_length=20_000, description="Comma-separated parameter names (default: all)."),
    ] = None,
    robust: Annotated[
        Robust, Form(description="'cauchy' (default; robust), 'huber' or 'none' (plain LSQ).")
    ] = DEFAULT_ROBUST,
    # Not nullable below: a form field cannot carry null (omit one for its default).
    noise_position_mm: Annotated[
        float, Form(gt=0, le=1e6, allow_inf_nan=False, description="σ position, mm.")
    ] = None,
    noise_orientation_deg: Annotated[
        float, Form(gt=0, le=1e6, allow_inf_nan=False, description="σ orientation, deg.")
    ] = None,
    max_iterations: Annotated[int, Form(ge=1, le=10_000, description="Per fit.")] = 100,
    allow_outside_limits: Annotated[
        bool, Form(description="Accept rows outside the joint limits (default: 422).")
    ] = False,
    time_limit_s: Annotated[
        float,
        Form(gt=0, le=86_400, allow_inf_nan=False, description="Seconds (as in the JSON route)."),
    ] = None,
    holdout: Annotated[
        float,
        Form(gt=0, lt=1, allow_inf_nan=False, description="Fraction held out as validation."),
    ] = None,
    folds: Annotated[
        int, Form(ge=2, le=20, description="k-fold CV when no holdout (default 5).")
    ] = 5,
    seed: Annotated[int, Form(ge=0, le=2**32 - 1, description="Seed of holdout/folds.")] = 0,
    compliance: Annotated[
        bool,
        Form(description="Also estimate the joint compliances (needs a 'payload_kg' column)."),
    ] = False,
) -> CalibrationResponse:
    """The same calibration as the JSON variant, from an uploaded CSV file of measurements."""
    await refuse_unknown_form_fields(request)
    model = await resolve_robot(RobotRef(robot_id=robot_id), store)
    raw = await file.read()
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise InputError(("body", "file"), "the CSV file is not UTF-8 text") from None
    with at("file"):
        table = await runner.run("csv", parse_measurement_table, text)
        ms = table.measurement_set()
    if ms.n_joints != model.n_joints:
        raise InputError(
            ("body", "file"),
            f"the file has {ms.n_joints} joint columns (q1..q{ms.n_joints}); the robot"
            f" {robot_id!r} has {model.n_joints} joints",
        )
    ids = list(table.ids)
    unit_warnings = checked_poses(
        model, ms.q_deg, ids, "file", allow_outside_limits, lines=table.lines
    )
    check_count(len(ids), settings.max_candidates, ("body", "file"), "measurements")
    names = None
    if parameters is not None and parameters.strip():
        names = [p.strip() for p in parameters.split(",") if p.strip()]
    noise = None
    if noise_position_mm is not None or noise_orientation_deg is not None:
        noise = Noise(
            position_mm=noise_position_mm or 1.0, orientation_deg=noise_orientation_deg or 1.0
        )
    job = Job(
        nominal=model,
        nominal_robot_id=robot_id,
        measurements=ms,
        ids=ids,
        validation=None,
        parameters=parameter_names(model, names, compliance),
        noise=core_noise(noise),
        robust=robust,
        max_iterations=max_iterations,
        name=None,
        warnings=tuple(unit_warnings),
        lines=table.lines,
        time_limit_s=_limit(time_limit_s, settings.max_time_limit_s),
        holdout=holdout,
        folds=folds,
        seed=seed,
        compliance=compliance,
    )
    request = {
        "robot_id": robot_id,
        "file": file.filename or "upload.csv",
        "csv": text,
        "parameters": names,
        "robust": robust,
        "noise": None if noise is None else noise.model_dump(),
        "max_iterations": max_iterations,
        "allow_outside_limits": allow_outside_limits,
        "holdout": holdout,
        "folds": folds,
        "seed": seed,
        "compliance": compliance,
    }
    return await run_job(job, request, store, runner)


@router.get("", response_model=StoredList, summary="List stored calibrations")
async def list_calibrations(
    store: StoreDep,
    limit: Annotated[int, Query(ge=1, le=1000, description="Most ids returned.")] = 100,
    offset: Annotated[int, Query(ge=0, le=10**9, description="Ids skipped first.")] = 0,
) -> dict[str, Any]:
    """Ids of stored calibrations, newest first."""
    return {"items": await in_thread(store.list_results, "calibration", limit, offset)}


async def _stored(store: Store, calibration_id: str) -> dict[str, Any]:
    result = await in_thread(store.get_result, "calibration", calibration_id)
    if result is None:
        raise NotFoundError(f"no stored calibration with id {calibration_id!r}")
    return result


@router.get("/{calibration_id}", response_model=CalibrationResponse, summary="Read a calibration")
async def get_calibration(calibration_id: ResultId, store: StoreDep) -> dict[str, Any]:
    """The stored calibration exactly as it was returned, or 404."""
    return await _stored(store, calibration_id)


@router.get(
    "/{calibration_id}/report",
    response_class=HTMLResponse,
    summary="HTML report of a calibration",
    responses={200: {"content": {"text/html": {}}, "description": "A self-contained page."}},
)
async def calibration_report(calibration_id: ResultId, store: StoreDep) -> HTMLResponse:
    """A page a person reads: estimates, residuals before/after, indices (app.report)."""
    from app.report import render_calibration_report

    stored = await _stored(store, calibration_id)
    html = await in_thread(render_calibration_report, stored)
    return HTMLResponse(html)
