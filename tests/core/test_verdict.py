"""The verdict: a clean calibration is good; each flaw lowers the grade through its named check."""

from dataclasses import replace

import numpy as np
import pytest
import scipy.stats

from core.diagnostics import diagnose
from core.estimation import calibrate
from core.measurement_set import MeasurementSet
from core.measurements import Noise
from core.robot import load_example
from core.simulation import simulate_measurements
from core.validation import ValidationReport, cross_validate, validate
from core.verdict import (
    CHI2_PROBABILITY,
    CONDITION_LIMIT,
    LIKELY_CAUSES,
    MAX_OUTLIER_FRACTION,
    assess,
    check_chi2,
    check_conditioning,
    check_correlation,
    check_outliers,
    check_significance,
    check_validation,
    grade_of,
    scaled_condition_number,
    what_to_check,
)

NOMINAL = load_example("seed", "nominal")
REAL = load_example("seed", "real")
NOISE = Noise(position_mm=0.02, orientation_deg=0.01)
LIMITS = NOMINAL.joint_limits_deg()


def _q(n, seed):
    return np.random.default_rng(seed).uniform(LIMITS[:, 0], LIMITS[:, 1], (n, 6))


Q = _q(80, 0)
CLEAN = simulate_measurements(REAL, Q, "position", NOISE, seed=1)


def _checks(verdict):
    return {c.name: c.severity for c in verdict.checks}


def test_clean_calibration_is_good_with_no_warning():
    res = calibrate(NOMINAL, CLEAN, noise=NOISE)
    diag = diagnose(NOMINAL, CLEAN, NOISE, None, res.model, res.parameters)
    vs = simulate_measurements(REAL, _q(100, 5), "position", NOISE, seed=6)
    val = validate(NOMINAL, res.model, vs)
    verdict = assess(res, CLEAN, NOISE, val, diag.warnings)
    assert diag.warnings == ()
    assert verdict.grade == "good", verdict.reasons
    assert all(s in ("pass", "note") for s in _checks(verdict).values())
    assert len(verdict.reasons) == len(verdict.checks) == 9
    # The same with cross-validation in place of validation measurements.
    names = list(res.parameters)
    cv = cross_validate(
        NOMINAL, CLEAN, lambda s: calibrate(NOMINAL, s, parameters=names, noise=NOISE).model
    )
    assert assess(res, CLEAN, NOISE, cv).grade == "good"


def test_unconverged_fit_fails():
    res = calibrate(NOMINAL, CLEAN, noise=NOISE, max_iterations=1)
    assert not res.converged
    verdict = assess(res, CLEAN, NOISE)
    assert verdict.grade == "failed" and _checks(verdict)["convergence"] == "fatal"
    assert "without converging" in verdict.reasons[0]


def test_noise_too_small_or_too_large_shows_in_chi2():
    res = calibrate(NOMINAL, CLEAN, noise=Noise(0.01))  # true σ 0.02: χ² ≈ 4
    v = assess(res, CLEAN, Noise(0.01))
    assert _checks(v)["chi2"] == "major" and v.grade == "suspect"
    res = calibrate(NOMINAL, CLEAN, noise=Noise(0.05))
    v = assess(res, CLEAN, Noise(0.05))
    assert _checks(v)["chi2"] == "minor" and v.grade == "acceptable"


def test_chi2_limits_are_the_chi2_quantiles():
    dof = 213
    tail = (1 - CHI2_PROBABILITY) / 2
    hi = scipy.stats.chi2.ppf(1 - tail, dof) / dof
    lo = scipy.stats.chi2.ppf(tail, dof) / dof
    assert check_chi2(hi * 0.999, dof, True, 1.0).severity == "pass"
    assert check_chi2(hi * 1.001, dof, True, 1.0).severity == "major"
    assert check_chi2(lo * 0.999, dof, True, 1.0).severity == "minor"
    assert check_chi2(101.0, dof, True, 1.0).severity == "fatal"
    assert check_chi2(50.0, dof, False, 7.0).severity == "note"


def test_gross_errors_make_it_suspect_and_robust_fit_acceptable():
    ms = simulate_measurements(
        REAL, Q, "position", NOISE, seed=1, outlier_fraction=0.1, outlier_mm=2.0
    )
    res = calibrate(NOMINAL, ms, noise=NOISE)
    v = assess(res, ms, NOISE)
    assert _checks(v)["outliers"] == "major" and v.grade in ("suspect", "failed")
    robust = calibrate(NOMINAL, ms, noise=NOISE, robust="huber")
    v = assess(robust, ms, NOISE, robust=True)
    assert _checks(v)["outliers"] == "minor"
    assert _checks(v)["chi2"] == "pass"


def test_joint_scale_error_leaves_a_trend():
    # The controller reports joint 2 with a 0.3 % gear-ratio error: no geometric offset absorbs it.
    q_reported = Q.copy()
    q_reported[:, 1] *= 1.003
    ms = MeasurementSet(q_reported, CLEAN.kinds, CLEAN.values)
    res = calibrate(NOMINAL, ms, noise=NOISE)
    v = assess(res, ms, NOISE)
    assert _checks(v)["residual_structure"] == "major"
    # The fit spreads the effect, so the trend may show against a neighbouring joint.
    assert "trends with joint" in next(r for r in v.reasons if "not noise" in r)
    assert (
        _checks(assess(calibrate(NOMINAL, CLEAN, noise=NOISE), CLEAN, NOISE))["residual_structure"]
        == "pass"
    )


def test_misconfiguration_warnings_make_it_suspect():
    res = calibrate(NOMINAL, CLEAN, noise=NOISE)
    v = assess(res, CLEAN, NOISE, warnings=("the positions look like metres",))
    assert v.grade == "suspect" and _checks(v)["misconfiguration"] == "major"


def test_validation_check():
    def report(after, before=10.0):
        return ValidationReport(
            status="converged",
            source="validation",
            n_measurements=10,
            n_coordinates=30,
            rms_before_mm=before,
            rms_after_mm=after,
            max_before_mm=before,
            max_after_mm=after,
            errors_after_mm=np.full(10, after),
        )

    per_coord = 0.02 * np.sqrt(3)  # a position error of 3 coordinates at σ 0.02
    assert check_validation(report(per_coord), 0.02).severity == "pass"
    assert check_validation(report(2 * per_coord), 0.02).severity == "major"
    assert check_validation(report(11.0), 0.02).severity == "fatal"


def test_scaled_condition_number_ignores_units():
    rng = np.random.default_rng(0)
    q, _ = np.linalg.qr(rng.normal(size=(50, 4)))
    e = q * np.array([1.0, 1e3, 1e-3, 5.0])  # orthogonal columns in wildly different units
    assert np.linalg.cond(e) > 1e5
    assert scaled_condition_number(e) == pytest.approx(1.0)
    e[:, 3] = e[:, 0] / 1.0 + 1e-3 * q[:, 3]
    assert scaled_condition_number(e) > CONDITION_LIMIT
    assert check_conditioning(scaled_condition_number(e)).severity in ("minor", "major")


def test_correlation_and_significance_are_notes():
    corr = np.array([[1.0, 0.97, 0.1], [0.97, 1.0, 0.2], [0.1, 0.2, 1.0]])
    c = check_correlation(["a", "b", "c"], corr)
    assert c.severity == "note" and "a/b (0.970)" in c.reason
    est = [
        type("E", (), {"name": "a", "nominal": 0.0, "estimate": 0.1, "std": 0.1})(),
        type("E", (), {"name": "b", "nominal": 0.0, "estimate": 0.3, "std": 0.1})(),
    ]
    s = check_significance(est)
    assert s.severity == "note" and "a" in s.reason and "b" not in s.reason.split(":")[1]
    assert grade_of([c, s]) == "good"


def test_held_base_with_offset_leaves_a_bias():
    res_full = calibrate(NOMINAL, CLEAN, noise=NOISE)
    names = [n for n in res_full.parameters if n not in ("base.x", "base.y")]
    shifted = replace(REAL, base=replace(REAL.base, x=0.05))  # 2.5 σ along x, not estimated
    ms = simulate_measurements(shifted, Q, "position", NOISE, seed=1)
    res = calibrate(NOMINAL, ms, parameters=names, noise=NOISE)
    v = assess(res, ms, NOISE)
    assert _checks(v)["residual_structure"] == "major", v.reasons


# --- the one judge: usable or not, and what to check (formerly core.diagnosis) ---------------
def test_a_right_set_up_is_usable_and_wrong_ones_fail_with_what_to_check():
    """Radians given as degrees and a wrong joint order fail under plain least squares and
    under a robust loss (which must not hide the misfit by flagging everything)."""
    q = np.random.default_rng(2).uniform(-100, 100, size=(60, 6))
    noise = Noise(position_mm=0.02)
    ms = simulate_measurements(REAL, q, "position", noise, seed=1)
    good = calibrate(NOMINAL, ms, noise=noise)
    assert good.verdict.usable and what_to_check(good.verdict) is None
    as_radians = MeasurementSet(np.radians(ms.q_deg), ms.kinds, ms.values)
    swapped = MeasurementSet(ms.q_deg[:, [0, 2, 1, 3, 4, 5]], ms.kinds, ms.values)
    for data in (as_radians, swapped):
        for robust in ("none", "cauchy"):
            verdict = calibrate(NOMINAL, data, noise=noise, robust=robust).verdict
            assert verdict.grade == "failed" and not verdict.usable, robust
            advice = what_to_check(verdict)
            assert advice is not None and all(c in advice for c in LIKELY_CAUSES)


def test_most_measurements_flagged_is_a_misfit_not_blunders():
    residuals = np.zeros((60, 3))
    allowed = check_outliers(residuals, 0.02, list(range(5)), robust=True)
    assert allowed.severity == "minor"  # more than chance, fewer than the misfit share
    flagged = int(MAX_OUTLIER_FRACTION * 60) + 1
    misfit = check_outliers(residuals, 0.02, list(range(flagged)), robust=True)
    assert misfit.severity == "fatal" and f"{flagged} of 60" in misfit.reason
    at_share = check_outliers(residuals, 0.02, list(range(int(MAX_OUTLIER_FRACTION * 60))), True)
    assert at_share.severity == "minor"


def test_a_suspect_fit_is_usable_and_says_what_to_check():
    """σ stated 4× too small: χ² major (suspect), the model is still for use, with advice."""
    verdict = calibrate(NOMINAL, CLEAN, noise=Noise(position_mm=0.005)).verdict
    assert verdict.grade == "suspect" and verdict.usable
    assert "noise figure" in what_to_check(verdict)
