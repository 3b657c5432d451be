"""calibrate() answers the verdict, the misconfiguration findings and the held-out figures."""

import numpy as np
import pytest

from core.errors import InputError
from core.estimation import calibrate
from core.measurement_set import MeasurementSet
from core.measurements import Noise
from core.robot import load_example
from core.simulation import simulate_measurements

NOMINAL = load_example("seed", "nominal")
REAL = load_example("seed", "real")
NOISE = Noise(position_mm=0.02, orientation_deg=0.01)
LIMITS = NOMINAL.joint_limits_deg()
Q = np.random.default_rng(0).uniform(LIMITS[:, 0], LIMITS[:, 1], (80, 6))
CLEAN = simulate_measurements(REAL, Q, "position", NOISE, seed=1)


def test_clean_calibration_is_good_and_cross_validated():
    res = calibrate(NOMINAL, CLEAN, noise=NOISE, folds=5)
    assert res.verdict.grade == "good" and res.findings == ()
    rep = res.validation_report
    assert rep.source == "cross_validation" and rep.folds == 5 and rep.n_measurements == 80
    assert res.rms_after_mm < rep.rms_after_mm < 2 * res.rms_after_mm
    assert "validation" in {c.name for c in res.verdict.checks}
    plain = calibrate(NOMINAL, CLEAN, noise=NOISE, assess=False)
    assert plain.verdict is None and plain.validation_report is None
    assert plain.parameters == res.parameters


def test_holdout_fraction_validates_on_the_held_part():
    res = calibrate(NOMINAL, CLEAN, noise=NOISE, holdout=0.25, seed=3)
    rep = res.validation_report
    assert rep.source == "holdout" and rep.n_measurements == 20
    assert len(res.residuals_after) == 60
    assert res.validation_rms_mm == pytest.approx(rep.rms_after_mm)
    assert res.verdict.grade == "good"
    with pytest.raises(InputError) as err:
        calibrate(NOMINAL, CLEAN, noise=NOISE, holdout=0.25, validation=CLEAN)
    assert err.value.field == "holdout"


def test_misconfiguration_leads_the_warnings_and_lowers_the_verdict():
    ms = MeasurementSet(np.radians(Q), CLEAN.kinds, CLEAN.values)
    res = calibrate(NOMINAL, ms, noise=NOISE)
    assert [f.code for f in res.findings] == ["joint_radians"]
    assert res.warnings[0] == res.findings[0].message
    assert res.verdict.grade in ("suspect", "failed")
    assert "misconfiguration" in {c.name for c in res.verdict.checks if c.severity == "major"}


def test_robust_fit_cross_validates_on_the_inliers():
    ms = simulate_measurements(
        REAL, Q, "position", NOISE, seed=1, outlier_fraction=0.1, outlier_mm=2.0
    )
    res = calibrate(NOMINAL, ms, noise=NOISE, robust="huber", folds=5)
    assert res.validation_report.n_measurements == len(ms) - len(res.outliers)
    assert res.verdict.grade == "acceptable"  # outliers rejected: check them
    assert {c.name: c.severity for c in res.verdict.checks}["validation"] == "pass"
