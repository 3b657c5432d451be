"""Each misconfiguration injected into simulated data raises its warning, and no other; a
clean calibration raises none."""

from dataclasses import replace

import numpy as np
import pytest

from core.diagnostics import (
    IMPLAUSIBLE_FRACTION,
    MIN_ROWS_PER_PARAMETER,
    diagnose,
    quick_fit,
)
from core.estimation import calibrate
from core.measurement_set import MeasurementSet
from core.measurements import Noise
from core.robot import Frame, load_example
from core.simulation import simulate_measurements

NOMINAL = load_example("seed", "nominal")
REAL = load_example("seed", "real")
NOISE = Noise(position_mm=0.02, orientation_deg=0.01)
LIMITS = NOMINAL.joint_limits_deg()
Q = np.random.default_rng(0).uniform(LIMITS[:, 0], LIMITS[:, 1], (60, 6))
CLEAN = simulate_measurements(REAL, Q, "position", NOISE, seed=1)
JIG = np.array(["x", "y", "z"] * 60)
Q_JIG = np.random.default_rng(3).uniform(LIMITS[:, 0], LIMITS[:, 1], (180, 6))


def _codes(ms, noise=NOISE, parameters=None, nominal=NOMINAL):
    res = calibrate(nominal, ms, parameters=parameters, noise=noise)
    diag = diagnose(nominal, ms, noise, parameters, res.model, res.parameters)
    assert len(diag.warnings) == len(diag.findings)
    return [f.code for f in diag.findings], diag


def _identifiable_without_base():
    names = calibrate(NOMINAL, CLEAN, noise=NOISE).parameters
    return [n for n in names if not n.startswith("base.")]


def test_clean_calibration_raises_no_warning():
    codes, diag = _codes(CLEAN)
    assert codes == [] and diag.warnings == ()
    assert diag.tried == ()  # a fit at the noise level tries no hypothesis
    assert _codes(CLEAN, noise=None)[0] == []
    jig = simulate_measurements(REAL, Q_JIG, JIG, NOISE, seed=2)
    assert _codes(jig)[0] == []
    assert _codes(CLEAN, parameters=_identifiable_without_base())[0] == []


def test_joint_values_in_radians():
    ms = MeasurementSet(np.radians(Q), CLEAN.kinds, CLEAN.values)
    assert _codes(ms)[0] == ["joint_radians"]


def test_two_joint_columns_swapped():
    swapped = Q.copy()
    swapped[:, [1, 2]] = Q[:, [2, 1]]
    ok = np.all((swapped >= LIMITS[:, 0]) & (swapped <= LIMITS[:, 1]), axis=1)
    ms = MeasurementSet(swapped[ok], CLEAN.kinds[ok], CLEAN.values[ok])
    codes, diag = _codes(ms)
    assert codes == ["joints_swapped"]
    assert "2 and 3" in diag.warnings[0]


def test_joint_sign_flipped():
    flipped = Q.copy()
    flipped[:, 3] = -Q[:, 3]
    codes, diag = _codes(MeasurementSet(flipped, CLEAN.kinds, CLEAN.values))
    assert codes == ["joint_sign"]
    assert "joint 4" in diag.warnings[0]


def test_positions_in_metres():
    values = CLEAN.values.copy()
    values[:, :3] /= 1000.0
    assert _codes(MeasurementSet(Q, CLEAN.kinds, values))[0] == ["metres"]


def test_frame_far_from_base_with_base_not_estimated():
    far = replace(REAL, base=Frame(x=2000, y=-500, z=300, rz=30))
    ms = simulate_measurements(far, Q, "position", NOISE, seed=1)
    assert _codes(ms, parameters=_identifiable_without_base())[0] == ["base_not_estimated"]


def test_measured_axis_mislabelled():
    jig = simulate_measurements(REAL, Q_JIG, JIG, NOISE, seed=2)
    wrong = JIG.copy()
    wrong[JIG == "x"], wrong[JIG == "y"] = "y", "x"  # values for x, labelled y (and back)
    assert _codes(MeasurementSet(Q_JIG, wrong, jig.values))[0] == ["measure_mismatch"]


def test_position_columns_mislabelled():
    values = CLEAN.values.copy()
    values[:, [0, 1]] = CLEAN.values[:, [1, 0]]
    assert _codes(MeasurementSet(Q, CLEAN.kinds, values))[0] == ["measure_mismatch"]


def test_too_few_measurements_for_the_parameters():
    ms = CLEAN.subset(range(20))  # 60 rows for 27 parameters
    codes, diag = _codes(ms)
    assert codes == ["too_few_measurements"]
    assert diag.findings[0].evidence < MIN_ROWS_PER_PARAMETER


def test_implausible_change_of_a_link_length():
    joints = list(REAL.joints)
    joints[1] = replace(joints[1], a=joints[1].a * 1.2)  # a 350 mm link 20 % longer
    ms = simulate_measurements(replace(REAL, joints=tuple(joints)), Q, "position", NOISE, seed=1)
    codes, diag = _codes(ms)
    assert codes == ["implausible_change"]
    assert "j2.a" in diag.warnings[0]
    assert diag.findings[0].evidence == pytest.approx(0.2 / IMPLAUSIBLE_FRACTION, rel=0.05)


def test_instrument_frame_far_away_is_not_implausible_when_base_is_estimated():
    far = replace(REAL, base=Frame(x=2000, y=-500, z=800, rz=30))
    ms = simulate_measurements(far, Q, "position", NOISE, seed=1)
    assert _codes(ms)[0] == []


def test_quick_fit_matches_the_full_calibration_on_clean_data():
    res = calibrate(NOMINAL, CLEAN, noise=NOISE)
    fit = quick_fit(NOMINAL, CLEAN, NOISE.position_mm, list(res.parameters), evaluations=30)
    assert fit.reduced_chi2 == pytest.approx(res.reduced_chi2, rel=1e-3)
    # The linearized fit (one Gauss–Newton step) screens hypotheses: from the nominal (errors
    # of degrees) it does not reach the noise, from the calibrated model it does.
    assert quick_fit(NOMINAL, CLEAN, NOISE.position_mm).reduced_chi2 > 10
    near = simulate_measurements(REAL, Q, "position", NOISE, seed=1)
    assert quick_fit(res.model, near, NOISE.position_mm).reduced_chi2 < 1.5


def test_misconfiguration_is_found_without_a_noise_figure():
    ms = MeasurementSet(np.radians(Q), CLEAN.kinds, CLEAN.values)
    assert _codes(ms, noise=None)[0] == ["joint_radians"]
    values = CLEAN.values.copy()
    values[:, :3] /= 1000.0
    assert _codes(MeasurementSet(Q, CLEAN.kinds, values), noise=None)[0] == ["metres"]
