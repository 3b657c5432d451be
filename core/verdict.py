"""The verdict on a finished calibration: good / acceptable / suspect / failed, with reasons.

Each reason is a named check with a threshold constant below. A check ends ``pass``, ``note``
(worth knowing, does not lower the grade), ``minor`` (→ at best *acceptable*), ``major`` (→ at
best *suspect*) or ``fatal`` (→ *failed*); the grade is the worst outcome.

====================  ============================================================================
check                 rule
====================  ============================================================================
convergence           the fit met a ``least_squares`` tolerance (else fatal)
chi2                  σ given: ``ν·χ²_red ~ χ²_ν`` (ν = inlier rows − parameters). Above the
                      :data:`CHI2_PROBABILITY` quantile: major (the model misses an error, or σ
                      is too small); reduced χ² above :data:`FAILED_CHI2` (residuals ≥ 10 σ):
                      fatal; below the lower quantile: minor (σ overstated). No σ: note.
outliers              measurements whose position residual, squared and summed over its k
                      coordinates, exceeds ``s²·χ²_k(0.9973)`` (3σ rule); more than the
                      :data:`OUTLIER_CONFIDENCE` binomial quantile of chance exceedances: major
                      (minor under a robust loss, which down-weighted them). A robust fit that
                      flags more than :data:`MAX_OUTLIER_FRACTION` of the measurements: fatal
                      (gross errors are rare: a misfit makes "outliers" of what it cannot
                      explain; under least squares the χ² check says it).
conditioning          condition number of the whitened Jacobian E_w at the estimate *after scaling
                      each column to unit norm* (the column-scaled condition number: it does not
                      depend on units, mm against rad). Rule of thumb: < :data:`CONDITION_LIMIT`
                      (Hollerbach & Wampler 1996; Joubair & Bonev); above: minor, above
                      :data:`CONDITION_SEVERE`: major.
correlation           parameter pairs with |ρ| > :data:`CORRELATION_LIMIT`: note (their
                      combination is well determined, not each value).
significance          estimates with |estimate − nominal| < :data:`SIGNIFICANCE_SIGMAS`·σ: note
                      (they could be held at nominal).
residual_structure    per-axis bias or a trend with a joint (:mod:`core.residual_structure`):
                      major.
validation            held-out error (:mod:`core.validation`): after ≥ before: fatal; per
                      coordinate above :data:`VALIDATION_RATIO_LIMIT` × the fit's residual per
                      coordinate (corrected by ``sqrt(m / (m − L))``): major (over-fitting, or
                      validation data from other conditions).
misconfiguration      any warning of :mod:`core.diagnostics`: major.
====================  ============================================================================

This is the one judge of a calibration: a model that is graded *failed* (or did not converge)
is not for use, and the service does not store it as a robot (:attr:`Verdict.usable`). When the
fit itself is the problem (χ² or outliers major or fatal), :func:`what_to_check` lists the usual
set-up mistakes (:data:`LIKELY_CAUSES`).
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
import scipy.stats

from core.compliance import measurement_jacobian
from core.measurement_set import MeasurementSet
from core.measurements import Noise, rows_per_pose
from core.residual_structure import residual_structure, signed_position_residuals
from core.validation import ValidationReport
from core.vocabulary import Outcome

Grade = Literal["good", "acceptable", "suspect", "failed"]
GRADES: tuple[str, ...] = ("good", "acceptable", "suspect", "failed")
Severity = Literal["pass", "note", "minor", "major", "fatal"]
_RANK = {"pass": 0, "note": 0, "minor": 1, "major": 2, "fatal": 3}

#: Two-sided probability of the χ²_ν interval that residuals matching the given σ fall in.
CHI2_PROBABILITY = 0.998
#: Reduced χ² beyond which the fit is called failed (RMS residual ≥ 10 × the given σ).
FAILED_CHI2 = 100.0
#: 3σ rule of one row: probability of the χ²_k quantile flagging one measurement.
OUTLIER_PROBABILITY = 0.9973
#: Confidence of the binomial bound on chance exceedances of the outlier limit.
OUTLIER_CONFIDENCE = 0.999
#: More flagged measurements than this share are a misfit, not blunders (fatal).
MAX_OUTLIER_FRACTION = 0.2
#: What to check when the model does not fit (the usual set-up mistakes).
LIKELY_CAUSES = (
    "units: lengths in mm and angles in degrees (radians or metres give residuals like these)",
    "joint order and signs: q1 is the base joint, each reading in the model's sense and zero",
    "measure frame: values in the robot's base frame (a tracker in its own frame needs the"
    " base.* parameters identified), and x/y/z/position/pose as the rows were measured",
    "the robot: the nominal model of this robot (robot_id), with the tool that was measured",
    "the noise figure, if it was given: σ is one standard deviation per coordinate",
)
#: Checks that say the model does not explain the measurements.
_FIT_CHECKS = ("chi2", "outliers")
#: Column-scaled condition number of E_w: rule of thumb for a well-posed calibration.
CONDITION_LIMIT = 100.0
#: Column-scaled condition number beyond which some parameter combination is barely determined.
CONDITION_SEVERE = 1000.0
#: |correlation| of two estimates above which they are reported as confounded.
CORRELATION_LIMIT = 0.95
#: Estimates within this many standard errors of nominal are "not significant".
SIGNIFICANCE_SIGMAS = 2.0
#: Held-out error per coordinate, over the fit's (dof-corrected), above which it is suspect.
VALIDATION_RATIO_LIMIT = 1.5
#: At most this many names are listed in one reason.
_LIST_LIMIT = 6


@dataclass(frozen=True)
class Check:
    """One named check: what was measured, against which threshold, and what it means."""

    name: str
    severity: Severity
    value: float | None
    threshold: float | None
    reason: str


@dataclass(frozen=True, kw_only=True)
class Verdict(Outcome):
    """The grade of a calibration and why.

    grade : ``"good" | "acceptable" | "suspect" | "failed"``, the worst check's.
    reasons : one sentence per check made, worst first.
    checks : the checks themselves (name, severity, value, threshold).
    """

    grade: Grade
    reasons: tuple[str, ...]
    checks: tuple[Check, ...]

    @property
    def usable(self) -> bool:
        """Whether the calibrated model is for use: converged and not graded failed."""
        return self.grade != "failed"


def what_to_check(verdict: Verdict) -> str | None:
    """One sentence when the fit does not explain the measurements (a χ² or outlier check major
    or fatal): those checks' reasons and :data:`LIKELY_CAUSES`; None otherwise."""
    bad = [
        c.reason
        for c in verdict.checks
        if c.name in _FIT_CHECKS and _RANK[c.severity] >= _RANK["major"]
    ]
    if not bad:
        return None
    return (
        f"the calibrated model does not fit the measurements: {'; '.join(bad)}. Check "
        + "; ".join(f"({i}) {c}" for i, c in enumerate(LIKELY_CAUSES, start=1))
    )


def _names(items: Sequence[str]) -> str:
    shown = ", ".join(items[:_LIST_LIMIT])
    return shown + (f" and {len(items) - _LIST_LIMIT} more" if len(items) > _LIST_LIMIT else "")


def check_convergence(status: str, iterations: int) -> Check:
    """Fatal unless the fit converged."""
    if status == "converged":
        return Check(
            "convergence",
            "pass",
            float(iterations),
            None,
            f"the fit converged ({iterations} Jacobian evaluations)",
        )
    return Check(
        "convergence",
        "fatal",
        float(iterations),
        None,
        f"the fit stopped without converging ({status}, {iterations} Jacobian evaluations): "
        "the estimate is not a least-squares solution; raise max_iterations or check the inputs",
    )


def check_chi2(reduced_chi2: float, dof: int, sigma_known: bool, sigma_scale: float) -> Check:
    """Reduced χ² against the χ²_ν / ν interval (module docstring)."""
    if not sigma_known:
        return Check(
            "chi2",
            "note",
            reduced_chi2,
            None,
            f"no noise σ given: σ estimated from the residuals as {sigma_scale:.3g} × the row "
            "weights; give 'noise' to test the fit against the instrument's σ",
        )
    if dof <= 0 or not math.isfinite(reduced_chi2):
        return Check(
            "chi2",
            "major",
            reduced_chi2,
            None,
            "no degrees of freedom left: the fit cannot be tested against the noise",
        )
    tail = (1.0 - CHI2_PROBABILITY) / 2.0
    lo = float(scipy.stats.chi2.ppf(tail, dof) / dof)
    hi = float(scipy.stats.chi2.ppf(1.0 - tail, dof) / dof)
    ratio = math.sqrt(reduced_chi2)
    if reduced_chi2 > FAILED_CHI2:
        return Check(
            "chi2",
            "fatal",
            reduced_chi2,
            FAILED_CHI2,
            f"the residuals are {ratio:.3g}× the given noise σ (reduced χ² {reduced_chi2:.3g}): "
            "the model does not describe these measurements (see the warnings)",
        )
    if reduced_chi2 > hi:
        return Check(
            "chi2",
            "major",
            reduced_chi2,
            hi,
            f"the residuals are {ratio:.3g}× the given noise σ (reduced χ² {reduced_chi2:.3g}, "
            f"expected at most {hi:.3g}): the model misses an error source, or σ is too small",
        )
    if reduced_chi2 < lo:
        return Check(
            "chi2",
            "minor",
            reduced_chi2,
            lo,
            f"the residuals are only {ratio:.3g}× the given noise σ (reduced χ² "
            f"{reduced_chi2:.3g}, expected at least {lo:.3g}): σ is overstated, so the standard "
            "errors are too large",
        )
    return Check(
        "chi2",
        "pass",
        reduced_chi2,
        hi,
        f"the residuals match the given noise (reduced χ² {reduced_chi2:.3g}, expected "
        f"{lo:.3g}–{hi:.3g})",
    )


def check_outliers(
    residuals: np.ndarray, sigma_mm: float, flagged: Sequence[int], robust: bool
) -> Check:
    """Count measurements beyond the 3σ limit of their k measured coordinates; compare with
    the binomial bound on chance exceedances (module docstring)."""
    finite = np.isfinite(residuals)
    k = finite.sum(axis=1)
    chi2 = np.nansum(residuals**2, axis=1) / sigma_mm**2
    limit = scipy.stats.chi2.ppf(OUTLIER_PROBABILITY, np.maximum(k, 1))
    beyond = np.flatnonzero((chi2 > limit) & (k > 0))
    n = residuals.shape[0]
    allowed = int(scipy.stats.binom.ppf(OUTLIER_CONFIDENCE, n, 1.0 - OUTLIER_PROBABILITY))
    count = len(flagged) if robust else beyond.size
    listed = list(flagged) if robust else [int(i) for i in beyond]
    if robust and n and count > MAX_OUTLIER_FRACTION * n:
        return Check(
            "outliers",
            "fatal",
            float(count),
            MAX_OUTLIER_FRACTION * n,
            f"{count} of {n} measurements are flagged as outliers (more than"
            f" {MAX_OUTLIER_FRACTION:.0%}): a misfit, not gross errors",
        )
    if count <= allowed:
        return Check(
            "outliers",
            "pass",
            float(count),
            float(allowed),
            f"{count} measurement(s) beyond 3σ, as many as chance gives ({allowed})",
        )
    where = _names([str(i) for i in listed])
    if robust:
        return Check(
            "outliers",
            "minor",
            float(count),
            float(allowed),
            f"{count} measurements were rejected as outliers (indices {where}), more than "
            f"chance gives ({allowed}): check them",
        )
    return Check(
        "outliers",
        "major",
        float(count),
        float(allowed),
        f"{count} measurements lie beyond 3σ of the fit (indices {where}), more than chance "
        f"gives ({allowed}): gross errors pull the fit; use a robust loss (robust='cauchy') or"
        " remove them",
    )


def scaled_condition_number(e_w: np.ndarray) -> float:
    """Condition number of ``e_w`` with every column scaled to unit norm (∞ if singular)."""
    norms = np.linalg.norm(e_w, axis=0)
    if e_w.size == 0 or np.any(norms == 0):
        return math.inf
    sv = np.linalg.svd(e_w / norms, compute_uv=False)
    return float(sv[0] / sv[-1]) if sv[-1] > 0 else math.inf


def check_conditioning(condition: float) -> Check:
    """Column-scaled condition number against the rule of thumb (module docstring)."""
    text = f"the column-scaled condition number of the whitened Jacobian is {condition:.3g}"
    if condition <= CONDITION_LIMIT:
        return Check(
            "conditioning",
            "pass",
            condition,
            CONDITION_LIMIT,
            f"{text} (well-posed: below {CONDITION_LIMIT:g})",
        )
    severity: Severity = "major" if condition > CONDITION_SEVERE else "minor"
    return Check(
        "conditioning",
        severity,
        condition,
        CONDITION_LIMIT,
        f"{text}, above the rule of thumb {CONDITION_LIMIT:g}: some parameter combination is "
        "barely determined by these poses; add poses that excite it (a selection) or estimate "
        "fewer parameters",
    )


def check_correlation(names: Sequence[str], correlation: np.ndarray) -> Check:
    """Pairs of estimates correlated above :data:`CORRELATION_LIMIT` (a note)."""
    c = np.abs(np.asarray(correlation, dtype=float))
    iu = np.triu_indices(len(names), 1)
    vals = c[iu]
    high = np.flatnonzero(np.nan_to_num(vals) > CORRELATION_LIMIT)
    worst = float(np.nanmax(vals)) if vals.size and np.isfinite(vals).any() else 0.0
    if not high.size:
        return Check(
            "correlation",
            "pass",
            worst,
            CORRELATION_LIMIT,
            f"no two estimates are correlated above {CORRELATION_LIMIT:g}",
        )
    order = high[np.argsort(-vals[high])]
    pairs = [f"{names[iu[0][k]]}/{names[iu[1][k]]} ({vals[k]:.3f})" for k in order]
    return Check(
        "correlation",
        "note",
        worst,
        CORRELATION_LIMIT,
        f"{high.size} pair(s) of estimates correlated above {CORRELATION_LIMIT:g}: "
        f"{_names(pairs)}; their combination is well determined, each value is not",
    )


def check_significance(estimates: Sequence[Any]) -> Check:
    """Estimates within :data:`SIGNIFICANCE_SIGMAS` standard errors of nominal (a note);
    ``estimates`` have ``name``, ``nominal``, ``estimate``, ``std``."""
    weak = [
        e.name
        for e in estimates
        if math.isfinite(e.std) and abs(e.estimate - e.nominal) < SIGNIFICANCE_SIGMAS * e.std
    ]
    if not weak:
        return Check(
            "significance",
            "pass",
            0.0,
            SIGNIFICANCE_SIGMAS,
            f"every estimate moved more than {SIGNIFICANCE_SIGMAS:g}σ from nominal",
        )
    return Check(
        "significance",
        "note",
        float(len(weak)),
        SIGNIFICANCE_SIGMAS,
        f"{len(weak)} estimate(s) within {SIGNIFICANCE_SIGMAS:g}σ of nominal: {_names(weak)} "
        "(the data do not show they differ from nominal)",
    )


def check_structure(residuals: np.ndarray, q_deg: np.ndarray) -> Check:
    """Per-axis bias and joint trends of the residuals (:mod:`core.residual_structure`)."""
    s = residual_structure(residuals, q_deg)
    found = [f"a mean of {b.mean_mm:+.3g} mm along {b.axis}" for b in s.biases]
    found += [f"{t.axis} trends with joint {t.joint} (r = {t.correlation:+.2f})" for t in s.trends]
    if not found:
        return Check(
            "residual_structure",
            "pass",
            0.0,
            None,
            f"the residuals show no bias or joint trend ({s.tests} tests)",
        )
    return Check(
        "residual_structure",
        "major",
        float(len(found)),
        None,
        f"the residuals are not noise: {_names(found)}; the model misses an effect (a frame "
        "not estimated, a joint scale or direction error)",
    )


def check_validation(report: ValidationReport, fit_rms_per_coordinate: float) -> Check:
    """Held-out error against the nominal and against the fit (module docstring)."""
    per_coord = report.rms_after_mm * math.sqrt(report.n_measurements / report.n_coordinates)
    ratio = per_coord / fit_rms_per_coordinate if fit_rms_per_coordinate > 0 else math.inf
    where = {
        "validation": f"on {report.n_measurements} validation measurements",
        "holdout": f"on {report.n_measurements} held-out measurements",
        "cross_validation": f"in {report.folds}-fold cross-validation over "
        f"{report.n_measurements} measurements",
    }[report.source]
    head = (
        f"{where} the RMS error is {report.rms_after_mm:.4g} mm after, "
        f"{report.rms_before_mm:.4g} mm before"
    )
    if report.rms_after_mm >= report.rms_before_mm:
        return Check(
            "validation",
            "fatal",
            ratio,
            1.0,
            f"{head}: the calibration does not improve held-out accuracy",
        )
    if ratio > VALIDATION_RATIO_LIMIT:
        return Check(
            "validation",
            "major",
            ratio,
            VALIDATION_RATIO_LIMIT,
            f"{head}, {ratio:.3g}× the fit's residual: the model over-fits these poses, or the "
            "validation poses were measured under other conditions",
        )
    return Check(
        "validation",
        "pass",
        ratio,
        VALIDATION_RATIO_LIMIT,
        f"{head} ({ratio:.3g}× the fit's residual)",
    )


def check_warnings(warnings: Sequence[str]) -> Check:
    """Each misconfiguration warning makes the calibration suspect."""
    if not warnings:
        return Check("misconfiguration", "pass", 0.0, None, "no sign of a misconfigured input")
    return Check(
        "misconfiguration",
        "major",
        float(len(warnings)),
        None,
        f"{len(warnings)} sign(s) of a misconfigured input: " + " / ".join(warnings),
    )


def grade_of(checks: Sequence[Check]) -> Grade:
    """The worst severity's grade."""
    worst = max((_RANK[c.severity] for c in checks), default=0)
    return GRADES[worst]  # type: ignore[return-value]


def assess(
    result: Any,
    measurements: MeasurementSet,
    noise: Noise | None,
    validation: ValidationReport | None = None,
    warnings: Sequence[str] = (),
    robust: bool = False,
) -> Verdict:
    """The verdict on a finished calibration.

    Parameters
    ----------
    result : the calibration (``core.estimation.CalibrationResult``): uses ``status``,
        ``iterations``, ``model``, ``parameters``, ``estimates``, ``correlation``,
        ``reduced_chi2``, ``sigma_scale``, ``outliers``.
    measurements : the measurements it was fitted to.
    noise : the σ given to the fit, or None (σ estimated).
    validation : held-out figures, if any (:mod:`core.validation`).
    warnings : misconfiguration warnings (:mod:`core.diagnostics`).
    robust : a robust loss was used (its outliers were down-weighted).
    """
    start = time.perf_counter()
    names = list(result.parameters)
    outliers = list(result.outliers)
    inlier = np.ones(len(measurements), dtype=bool)
    inlier[outliers] = False
    rows = int(rows_per_pose(measurements.kinds)[inlier].sum())
    dof = rows - len(names)
    weights = noise if noise is not None else Noise()
    sigma_mm = weights.position_mm * (1.0 if noise is not None else result.sigma_scale)
    if not math.isfinite(sigma_mm) or sigma_mm <= 0:
        sigma_mm = weights.position_mm
    residuals = signed_position_residuals(result.model, measurements)
    e_w = measurement_jacobian(result.model, measurements, names, weights)
    row_inlier = np.repeat(inlier, rows_per_pose(measurements.kinds))
    checks = [
        check_convergence(str(result.status), int(result.iterations)),
        check_chi2(float(result.reduced_chi2), dof, noise is not None, float(result.sigma_scale)),
        check_outliers(residuals, sigma_mm, outliers, robust),
        check_conditioning(scaled_condition_number(e_w[row_inlier])),
        check_correlation(names, result.correlation),
        check_significance(result.estimates),
        check_structure(residuals[inlier], measurements.q_deg[inlier]),
    ]
    if validation is not None:
        fit = residuals[inlier]
        n_coord = int(np.isfinite(fit).sum())
        fit_rms = math.sqrt(float(np.nansum(fit**2)) / n_coord) if n_coord else math.nan
        position_rows = n_coord
        correction = math.sqrt(rows / dof) if dof > 0 else math.inf
        checks.append(check_validation(validation, fit_rms * correction if position_rows else 0))
    checks.append(check_warnings(warnings))
    checks.sort(key=lambda c: -_RANK[c.severity] - (0.5 if c.severity == "note" else 0))
    grade = grade_of(checks)
    return Verdict(
        status="converged",
        message=f"{grade}: {sum(c.severity not in ('pass', 'note') for c in checks)} of "
        f"{len(checks)} checks flagged",
        elapsed_s=time.perf_counter() - start,
        grade=grade,
        reasons=tuple(c.reason for c in checks),
        checks=tuple(checks),
    )
