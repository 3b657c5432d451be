"""Issue 16 acceptance: a compliant PUMA-like robot, calibrated with and without compliances."""

from dataclasses import replace

import numpy as np
import pytest

from core.compliance import model_loads, robot_forward_kinematics
from core.errors import EstimationError, MeasurementError
from core.estimation import calibrate, predicted_tcp_rms_mm
from core.measurement_io import format_measurements_csv, parse_measurements_csv
from core.measurement_set import MeasurementSet
from core.measurements import Noise
from core.robot import RobotModel, load_example
from core.simulation import simulate

#: Known joint compliances of the simulated robot, µrad/(N·m) (issue 16: 5–20).
TRUE_COMPLIANCE = (8.0, 12.0, 15.0, 20.0, 5.0, 10.0)
NOISE = Noise(position_mm=0.02)
N_MEAS = 80
PAYLOAD_KG = 10.0
#: A payload not used for fitting (the fit sees 0 and 10 kg).
VALIDATION_KG = 5.0


def compliant(model: RobotModel, compliance) -> RobotModel:
    joints = tuple(replace(j, compliance=c) for j, c in zip(model.joints, compliance, strict=True))
    return replace(model, joints=joints)


@pytest.fixture(scope="module")
def case():
    nominal = load_example("puma560")
    real = compliant(load_example("puma560", "real"), TRUE_COMPLIANCE)
    rng = np.random.default_rng(16)
    limits = nominal.joint_limits_deg()
    q = rng.uniform(limits[:, 0], limits[:, 1], (N_MEAS, 6))
    payload = np.where(np.arange(N_MEAS) % 2 == 0, PAYLOAD_KG, 0.0)  # half of them loaded
    sim = simulate(real, q, "position", NOISE, seed=1, payload_kg=payload)
    q_val = rng.uniform(limits[:, 0], limits[:, 1], (200, 6))
    with_c = calibrate(nominal, sim.measurements, noise=NOISE, compliance=True)
    without = calibrate(nominal, sim.measurements, noise=NOISE)
    return nominal, real, sim.measurements, q_val, with_c, without


def _validation_rms(model, real, q_val):
    loads = model_loads(real, VALIDATION_KG, q_val.shape[0])
    err = robot_forward_kinematics(model, q_val, loads) - robot_forward_kinematics(
        real, q_val, loads
    )
    return float(np.sqrt(np.mean(np.sum(err[:, :3, 3] ** 2, axis=1))))


def test_compliance_estimates_lie_within_three_sigma_of_the_truth(case):
    _, _, _, _, result, _ = case
    estimated = {e.name: e for e in result.estimates if e.name.endswith(".compliance")}
    # Joint 1 is vertical: its compliance has no effect, and the result says so.
    assert "j1.compliance" in result.unidentifiable
    assert set(estimated) == {f"j{i}.compliance" for i in range(2, 7)}
    for name, e in estimated.items():
        truth = TRUE_COMPLIANCE[int(name[1]) - 1]
        assert abs(e.estimate - truth) <= 3 * e.std, (name, e)
        assert e.nominal == 0.0
    # The shoulder and elbow carry the big torques: estimated to better than 0.5 µrad/(N·m).
    assert estimated["j2.compliance"].std < 0.5 and estimated["j3.compliance"].std < 0.5
    # The calibrated robot keeps them (µrad/(N·m)).
    assert result.model.joints[1].compliance == pytest.approx(estimated["j2.compliance"].estimate)
    assert result.model.to_dict()["joints"][2]["compliance"] == pytest.approx(
        estimated["j3.compliance"].estimate
    )
    assert result.reduced_chi2 == pytest.approx(1.0, abs=0.3)


def test_validation_at_an_unused_payload_meets_cramer_rao_and_beats_geometry_only(case):
    _, real, meas, q_val, with_c, without = case
    rms_c = _validation_rms(with_c.model, real, q_val)
    rms_geo = _validation_rms(without.model, real, q_val)
    predicted = predicted_tcp_rms_mm(
        with_c.model, meas, with_c.parameters, NOISE, q_val, VALIDATION_KG
    )
    assert rms_c <= 1.5 * predicted
    assert rms_geo >= 3 * rms_c
    # The geometric-only fit cannot explain the sag: its residuals are far beyond the noise.
    assert without.reduced_chi2 > 10 and with_c.reduced_chi2 < 1.5


def test_cramer_rao_includes_the_compliance_parameters(case):
    _, _, meas, q_val, with_c, _ = case
    geometric = [n for n in with_c.parameters if not n.endswith(".compliance")]
    full = predicted_tcp_rms_mm(with_c.model, meas, with_c.parameters, NOISE, q_val, 20.0)
    geo_only = predicted_tcp_rms_mm(with_c.model, meas, geometric, NOISE, q_val, 20.0)
    assert full > geo_only  # more parameters, more uncertainty at a heavier payload


def test_compliance_without_any_payload_is_refused_naming_the_field():
    nominal = load_example("puma560")
    q = np.random.default_rng(0).uniform(-90, 90, (30, 6))
    meas = simulate(nominal, q, "position", NOISE, seed=0).measurements
    with pytest.raises(EstimationError) as err:
        calibrate(nominal, meas, noise=NOISE, compliance=True)
    assert err.value.field == "compliance"


def test_payload_on_the_last_axis_leaves_j6_unidentifiable_and_says_so():
    nominal = load_example("puma560")
    real = compliant(load_example("puma560", "real"), TRUE_COMPLIANCE)
    q = np.random.default_rng(3).uniform(-120, 120, (60, 6))
    on_axis = (-nominal.tool.x, -nominal.tool.y, 0.0)  # on axis 6, 120 mm out of the flange
    meas = simulate(real, q, "position", NOISE, seed=2, payload_kg=10.0, payload_com_mm=on_axis)
    meas = meas.measurements
    result = calibrate(nominal, meas, noise=NOISE, compliance=True)
    assert {"j1.compliance", "j6.compliance"} <= set(result.unidentifiable)
    assert "j2.compliance" in result.parameters


def test_payloads_in_json_lists_and_csv_round_trip():
    meas = MeasurementSet.from_lists(
        [[0.0] * 6, [10.0] * 6], ["position", "x"], [[1.0, 2.0, 3.0], 4.0], payload_kg=[5.0, None]
    )
    np.testing.assert_array_equal(meas.payload_kg, [5.0, 0.0])
    back = parse_measurements_csv(format_measurements_csv(meas))
    np.testing.assert_array_equal(back.payload_kg, meas.payload_kg)
    assert "payload_kg" in format_measurements_csv(meas).splitlines()[0]
    with pytest.raises(MeasurementError) as err:
        MeasurementSet.from_lists([[0.0] * 6], ["x"], [1.0], payload_kg=[-1.0])
    assert err.value.field == "measurements[0].payload_kg"
    with pytest.raises(MeasurementError) as err:
        MeasurementSet.from_lists([[0.0] * 6], ["x"], [1.0], payload_kg=[float("nan")])
    assert err.value.field == "measurements[0].payload_kg"
    with pytest.raises(MeasurementError, match="line 3"):
        parse_measurements_csv("q1,measure,value1,payload_kg\n0,x,1,2\n0,x,1,-2\n")


def test_robot_keeps_compliance_and_gravity_through_its_dict():
    model = compliant(load_example("puma560"), TRUE_COMPLIANCE)
    model = replace(model, gravity=(0.0, 0.0, 2.0))  # ceiling mount, normalized
    back = RobotModel.from_dict(model.to_dict())
    assert back == model and back.gravity == (0.0, 0.0, 1.0)
    np.testing.assert_allclose(back.compliance_rad(), np.array(TRUE_COMPLIANCE) * 1e-6)
    names = ["j2.compliance", "j2.a"]
    moved = back.with_parameters(names, np.array([3e-6, 431.0]))
    assert moved.joints[1].compliance == pytest.approx(3.0)
    np.testing.assert_allclose(moved.parameter_vector(names), [3e-6, 431.0])
    assert load_example("puma560").to_dict()["joints"][0]["compliance"] == 0.0
    assert "gravity" not in load_example("puma560").to_dict()


def test_robust_fit_and_validation_measurements_carry_the_payload(case):
    nominal, real, meas, q_val, with_c, without = case
    val = simulate(real, q_val[:60], "position", NOISE, seed=9, payload_kg=VALIDATION_KG)
    huber = calibrate(
        nominal,
        meas,
        noise=NOISE,
        compliance=True,
        robust="huber",
        validation=val.measurements,
    )
    assert huber.converged and not huber.outliers
    e2 = {e.name: e for e in huber.estimates}["j2.compliance"]
    assert abs(e2.estimate - TRUE_COMPLIANCE[1]) <= 3 * e2.std
    # Validation residuals include the noise (√3·0.02 mm per position) and the deflection.
    geo = calibrate(nominal, meas, noise=NOISE, validation=val.measurements)
    assert huber.validation_rms_mm < 0.05 < geo.validation_rms_mm
