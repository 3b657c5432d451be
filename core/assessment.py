"""Everything a user needs to trust a finished calibration, in one call: held-out validation
(:mod:`core.validation`), misconfiguration detectors (:mod:`core.diagnostics`) and the verdict
(:mod:`core.verdict`).

Validation source, in order: the caller's ``validation`` measurements (or the part a ``holdout``
fraction set aside before fitting, passed here as ``validation`` with ``source="holdout"``);
otherwise k-fold cross-validation when ``folds`` is given, re-fitting the same parameter set
with ``refit`` (measurements a robust fit flagged as outliers left out); otherwise none.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from core.calibration_problem import CalibrationProblem, least_squares_fit
from core.diagnostics import Diagnosis, diagnose
from core.measurement_set import MeasurementSet
from core.measurements import Noise
from core.robot import RobotModel
from core.validation import ValidationReport, ValidationSource, cross_validate, validate
from core.verdict import Verdict, assess
from core.vocabulary import Outcome


@dataclass(frozen=True, kw_only=True)
class Assessment(Outcome):
    """The verdict, the misconfiguration findings and the held-out figures of a calibration."""

    verdict: Verdict
    diagnosis: Diagnosis
    validation: ValidationReport | None


def assess_calibration(
    nominal: RobotModel,
    measurements: MeasurementSet,
    result: Any,
    noise: Noise | None,
    parameters: Sequence[str] | None = None,
    robust: bool = False,
    validation: MeasurementSet | None = None,
    source: ValidationSource = "validation",
    folds: int | None = None,
    seed: int = 0,
    refit: Callable[[MeasurementSet], RobotModel] | None = None,
) -> Assessment:
    """Validate, diagnose and grade ``result`` (a ``core.estimation.CalibrationResult``).

    Parameters
    ----------
    nominal, measurements, noise : the calibration's inputs (``measurements`` the fitted ones).
    parameters : the caller's fixed parameter list, or None (default set).
    robust : a robust loss was used.
    validation, source : held-out measurements and where they came from.
    folds, seed, refit : k-fold cross-validation when no validation set is given (``refit``
        fits the same parameter set to a subset).
    """
    start = time.perf_counter()
    report = None
    if validation is not None:
        report = validate(nominal, result.model, validation, source=source)
    elif folds is not None and refit is not None:
        # Under a robust loss the flagged outliers stay out of the cross-validation: the
        # figure is the error on good measurements, as the robust fit's is.
        keep = np.setdiff1d(np.arange(len(measurements)), np.asarray(result.outliers, int))
        # A fit that flags (nearly) everything has no good measurements to cross-validate on:
        # the verdict then stands on the fit alone.
        if keep.size >= max(folds, 2) * (len(result.parameters) // max(folds - 1, 1) + 1):
            report = cross_validate(
                nominal, measurements.subset(keep), refit, folds=folds, seed=seed
            )
    diagnosis = diagnose(
        nominal, measurements, noise, parameters, result.model, list(result.parameters)
    )
    verdict = assess(result, measurements, noise, report, diagnosis.warnings, robust=robust)
    return Assessment(
        status="converged",
        message=f"{verdict.grade}; {len(diagnosis.findings)} misconfiguration finding(s)",
        iterations=diagnosis.iterations + (report.iterations if report is not None else 0),
        elapsed_s=time.perf_counter() - start,
        warnings=diagnosis.warnings,
        verdict=verdict,
        diagnosis=diagnosis,
        validation=report,
    )


def refit_fixed(
    nominal: RobotModel,
    names: Sequence[str],
    start: RobotModel,
    noise: Noise | None,
    max_iterations: int,
) -> Callable[[MeasurementSet], RobotModel]:
    """A fit of the fixed set ``names`` to a subset of the measurements, by plain least squares
    from ``start``'s values (the full-data estimate: the same optimum, fewer iterations)."""
    weights = noise if noise is not None else Noise()

    def fit(subset: MeasurementSet) -> RobotModel:
        prob = CalibrationProblem(nominal, subset, weights)
        base = start.parameter_vector(prob.chain.names)
        cols = [prob.index[n] for n in names]
        out = least_squares_fit(prob, list(names), base[cols], base, "linear", 1.0, max_iterations)
        return prob.model_for(prob.values_for(list(names), out.theta, base))

    return fit


def with_assessment(
    result: Any,
    nominal: RobotModel,
    measurements: MeasurementSet,
    parameters: Sequence[str] | None,
    noise: Noise | None,
    robust: str,
    validation: MeasurementSet | None,
    source: ValidationSource,
    folds: int | None,
    seed: int,
    max_iterations: int,
) -> Any:
    """``result`` (a ``CalibrationResult``) with its ``verdict``, ``findings`` (their messages
    first in ``warnings``) and ``validation_report`` (:func:`assess_calibration`)."""
    start = time.perf_counter()
    refit = refit_fixed(nominal, result.parameters, result.model, noise, max_iterations)
    a = assess_calibration(
        nominal,
        measurements,
        result,
        noise,
        parameters=None if parameters is None else result.parameters,
        robust=robust != "none",
        validation=validation,
        source=source,
        folds=folds,
        seed=seed,
        refit=refit,
    )
    return replace(
        result,
        verdict=a.verdict,
        findings=a.diagnosis.findings,
        validation_report=a.validation,
        warnings=a.diagnosis.warnings + tuple(result.warnings),
        elapsed_s=result.elapsed_s + time.perf_counter() - start,
    )
