"""The result of a calibration (:func:`core.estimation.calibrate`): the calibrated model, the
estimates with their standard errors, the residuals before and after, and how it ended."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from core.diagnostics import Finding
from core.identifiability import Dependency
from core.model_selection import ModelSelection
from core.robot import RobotModel
from core.validation import ValidationReport
from core.verdict import Verdict
from core.vocabulary import Outcome


@dataclass(frozen=True)
class ParameterEstimate:
    """One estimated parameter, in interface units (mm, or degrees for angles)."""

    name: str
    nominal: float
    estimate: float
    std: float


@dataclass(frozen=True)
class CalibrationResult(Outcome):
    """The calibrated model and how it was reached.

    Attributes
    ----------
    model : the calibrated robot, same convention, joints, limits and name as the input.
    estimates : per estimated parameter, nominal / estimate / standard error (mm or degrees).
    parameters : the estimated parameter names, in column order of ``correlation``.
    unidentifiable : every model parameter these measurements cannot identify (at the estimate);
        they keep their nominal values.
    dependencies : for each unidentifiable name, the identified combination it moves with.
    correlation : array (L, L), correlation of the estimates.
    covariance : array (L, L), covariance in internal units (mm, rad).
    residuals_before, residuals_after : arrays (N,), per measurement the norm of its position
        residual (mm) with the nominal and the calibrated model. For ``pose`` measurements only
        the position part counts here; the orientation part is in ``orientation_*_deg``.
    orientation_before_deg, orientation_after_deg : arrays (N,), the rotation angle between
        measured and model orientation (degrees) for ``pose`` measurements, NaN for the others.
    rms_before_mm, rms_after_mm, max_before_mm, max_after_mm : over ``residuals_*`` (all
        measurements, outliers included).
    rms_after_inliers_mm : RMS over the measurements not flagged as outliers.
    validation_rms_mm, validation_rms_before_mm : the same RMS on held-out measurements with the
        calibrated and the nominal model, or None.
    outliers : indices of the measurements flagged under a robust loss (module docstring).
    sigma_scale : s, the noise scale used for the statistics (1 when the noise σ was given).
    reduced_chi2 : ``Σ r_w² / (m − L)`` over the inliers (≈ 1 when the model and σ are right).

    Outcome fields (:class:`core.vocabulary.Outcome`): ``iterations``, Jacobian evaluations
    summed over all fits; ``status`` ``"converged"`` (every fit met a tolerance of
    ``least_squares``; also the property ``converged``) or ``"iteration_limit"`` (a fit used up
    ``max_iterations``); ``message``; ``elapsed_s``; ``warnings`` (misconfiguration findings
    first, then e.g. the identified set grew at the estimate).

    selection : how the default parameter set was chosen (None for an explicit list).
    verdict : good / acceptable / suspect / failed with reasons (:mod:`core.verdict`).
    findings : misconfiguration detectors that fired (:mod:`core.diagnostics`).
    validation_report : held-out figures (validation set, holdout part or k-fold CV), or None.
    """

    model: RobotModel
    estimates: tuple[ParameterEstimate, ...]
    parameters: tuple[str, ...]
    unidentifiable: tuple[str, ...]
    dependencies: tuple[Dependency, ...]
    correlation: np.ndarray
    covariance: np.ndarray
    residuals_before: np.ndarray
    residuals_after: np.ndarray
    orientation_before_deg: np.ndarray
    orientation_after_deg: np.ndarray
    rms_before_mm: float
    rms_after_mm: float
    max_before_mm: float
    max_after_mm: float
    rms_after_inliers_mm: float
    validation_rms_mm: float | None
    validation_rms_before_mm: float | None
    outliers: tuple[int, ...]
    sigma_scale: float
    reduced_chi2: float
    selection: ModelSelection | None = None
    verdict: Verdict | None = None
    findings: tuple[Finding, ...] = ()
    validation_report: ValidationReport | None = None

    @property
    def converged(self) -> bool:
        """Every fit met a tolerance of ``least_squares`` (``status == "converged"``)."""
        return self.status == "converged"
