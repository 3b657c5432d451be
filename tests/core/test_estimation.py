"""Estimation against simulated ground truth (issue 4 acceptance), plus its contracts."""

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from core.estimation import EstimationError, calibrate, measurement_residuals
from core.frames import transform_from_frame
from core.jacobian import error_propagation, pose_jacobian
from core.kinematics import tcp_positions
from core.measurement_set import MeasurementSet
from core.measurements import Noise
from core.observability import predicted_rms_mm
from core.robot import Frame, load_example
from core.simulation import simulate, simulate_measurements

NOMINAL = load_example("seed", "nominal")
REAL = load_example("seed", "real")
NOISE = Noise(position_mm=0.02, orientation_deg=0.01)
JIG = np.array(["x", "y", "z"] * 20)
HAVE_SELECTION = (Path(__file__).resolve().parents[2] / "core" / "selection.py").exists()


def _random_q(model, n, seed):
    lim = model.joint_limits_deg()
    return np.random.default_rng(seed).uniform(lim[:, 0], lim[:, 1], (n, model.n_joints))


def _tcp_rms(model, real, q):
    """RMS TCP position error: sqrt(mean ||p_model − p_real||²) over the poses q."""
    d = tcp_positions(model, q) - tcp_positions(real, q)
    return float(np.sqrt(np.mean(np.sum(d**2, axis=1))))


def _cramer_rao(real, measurements, parameters, q_eval, noise=NOISE):
    """sqrt(mean trace(J C Jᵀ)), C from the whitened E of the measured poses (CONVENTIONS.md)."""
    e_w = error_propagation(real, measurements.q_deg, measurements.kinds, parameters, noise).E
    j_eval, _ = pose_jacobian(real, q_eval, parameters, orientation=False)
    return predicted_rms_mm(e_w, j_eval)


def _jig_poses(seed=0):
    """60 single-coordinate jig poses (x, y, z cycling): chosen by the selection engine from
    1000 candidates once it is in the tree, random poses before that."""
    if HAVE_SELECTION:
        from core.candidates import generate_candidates
        from core.selection import select_poses

        cands = generate_candidates(NOMINAL, 1000, kinds="xyz", seed=seed)
        sel = select_poses(NOMINAL, cands.q_deg, cands.kinds, 60, method="exchange", seed=seed)
        return cands.q_deg[sel.selected], cands.kinds[sel.selected]
    return _random_q(NOMINAL, 60, seed), JIG


@pytest.fixture(scope="module")
def jig():
    q, kinds = _jig_poses()
    ms = simulate_measurements(REAL, q, kinds, NOISE, seed=11)
    return ms, calibrate(NOMINAL, ms, noise=NOISE, robust="none")  # plain LSQ: Cramér–Rao


def test_jig_calibration_meets_cramer_rao_and_beats_nominal(jig):
    ms, res = jig
    q_eval = _random_q(NOMINAL, 500, seed=99)
    err = _tcp_rms(res.model, REAL, q_eval)
    pred = _cramer_rao(REAL, ms, list(res.parameters), q_eval)
    nominal_err = _tcp_rms(NOMINAL, REAL, q_eval)
    assert res.converged and res.status == "converged"
    assert err <= 1.5 * pred, (err, pred)
    assert err * 20 <= nominal_err, (err, nominal_err)
    # The identified set: 27 of 42 for single-coordinate data; tool rotations are not among them.
    assert len(res.parameters) == 27
    assert {"tool.rx", "tool.ry", "tool.rz", "base.z", "base.rz"} <= set(res.unidentifiable)
    assert set(res.parameters).isdisjoint(res.unidentifiable)
    assert set(res.parameters) | set(res.unidentifiable) == set(NOMINAL.parameter_names())
    assert [d.name for d in res.dependencies] == list(res.unidentifiable)
    j2d = next(d for d in res.dependencies if d.name == "base.z")
    assert "j1.d" in j2d.combination  # base.z moves with j1.d
    # Residuals at the noise floor after, millimetres before.
    assert res.residuals_before.shape == res.residuals_after.shape == (60,)
    assert res.rms_after_mm < 2 * NOISE.position_mm < res.rms_before_mm / 100
    assert res.max_after_mm >= res.rms_after_mm and res.max_before_mm >= res.rms_before_mm
    assert 0.4 < res.reduced_chi2 < 2.0
    assert res.outliers == ()


def test_calibrated_model_keeps_the_input_shape(jig):
    _, res = jig
    assert res.model.convention == NOMINAL.convention and res.model.name == NOMINAL.name
    assert [(j.min, j.max) for j in res.model.joints] == [(j.min, j.max) for j in NOMINAL.joints]
    assert res.model.tool.rx == NOMINAL.tool.rx  # unidentifiable: stays nominal
    by_name = {e.name: e for e in res.estimates}
    assert tuple(by_name) == res.parameters
    # Interface units: an angle in degrees, a length in mm.
    assert by_name["j2.theta"].nominal == -90.0
    assert by_name["j2.theta"].estimate == pytest.approx(res.model.joints[1].theta)
    assert by_name["tool.z"].estimate == pytest.approx(res.model.tool.z)


def test_standard_errors_and_correlation_are_the_gauss_markov_ones(jig):
    ms, res = jig
    names = list(res.parameters)
    e_w = error_propagation(res.model, ms.q_deg, ms.kinds, names, NOISE).E
    cov = np.linalg.inv(e_w.T @ e_w)
    np.testing.assert_allclose(res.covariance, cov, rtol=1e-6, atol=1e-14)
    std = np.sqrt(np.diag(cov))
    shown = np.array([e.std for e in res.estimates])
    is_angle = np.array(
        [n.split(".")[1] in ("theta", "alpha", "beta", "rx", "ry", "rz") for n in names]
    )
    np.testing.assert_allclose(shown, np.where(is_angle, np.degrees(std), std), rtol=1e-6)
    np.testing.assert_allclose(np.diag(res.correlation), 1.0)
    assert np.all(np.abs(res.correlation) <= 1 + 1e-9)
    np.testing.assert_allclose(res.correlation, res.correlation.T)


def test_standard_errors_match_monte_carlo_spread():
    q = _random_q(NOMINAL, 90, seed=4)
    kinds = np.array(["x", "y", "z"] * 30)
    draws = []
    for k in range(40):
        ms = simulate_measurements(REAL, q, kinds, NOISE, seed=1000 + k)
        res = calibrate(NOMINAL, ms, noise=NOISE)
        draws.append([e.estimate for e in res.estimates])
    names = res.parameters
    spread = np.std(np.array(draws), axis=0, ddof=1)
    predicted = np.array([e.std for e in res.estimates])
    # 40 draws: the sample std is within ±35 % of the truth with overwhelming probability.
    ratio = spread / predicted
    assert np.all((ratio > 0.6) & (ratio < 1.45)), dict(zip(names, ratio, strict=True))


def test_sigma_estimated_from_residuals_when_noise_not_given():
    q = _random_q(NOMINAL, 120, seed=5)
    ms = simulate_measurements(REAL, q, np.array(["x", "y", "z"] * 40), NOISE, seed=3)
    res = calibrate(NOMINAL, ms)
    # Weights Noise() are 1 mm, so the scale s is the noise σ in mm.
    assert res.sigma_scale == pytest.approx(0.02, rel=0.2)
    known = calibrate(NOMINAL, ms, noise=NOISE)
    np.testing.assert_allclose(
        [e.estimate for e in res.estimates], [e.estimate for e in known.estimates], atol=1e-8
    )
    np.testing.assert_allclose(
        [e.std for e in res.estimates],
        [e.std * res.sigma_scale / 0.02 for e in known.estimates],
        rtol=1e-5,
    )


@pytest.mark.parametrize("robust", ["huber", "cauchy"])
def test_robust_loss_survives_and_flags_gross_errors(robust):
    q = _random_q(NOMINAL, 60, seed=0)
    sim = simulate(REAL, q, JIG, NOISE, seed=100, outlier_fraction=0.05, outlier_mm=5.0)
    q_eval = _random_q(NOMINAL, 500, seed=98)
    plain = calibrate(NOMINAL, sim.measurements, noise=NOISE, robust="none")
    res = calibrate(NOMINAL, sim.measurements, noise=NOISE, robust=robust)
    pred = _cramer_rao(REAL, sim.measurements, list(res.parameters), q_eval)
    err = _tcp_rms(res.model, REAL, q_eval)
    assert err <= 2.0 * pred, (err, pred)
    assert _tcp_rms(plain.model, REAL, q_eval) > 10 * pred  # the gross errors do matter
    gross = set(np.flatnonzero(sim.gross).tolist())
    if robust == "cauchy":  # redescending: the gross errors lose all influence
        assert gross == set(res.outliers)
    else:  # Huber keeps a bounded pull, which can push an inlier or two past 3σ
        assert gross <= set(res.outliers) and len(res.outliers) <= len(gross) + 2
    assert any("robust" in w for w in plain.warnings)
    assert res.rms_after_inliers_mm < 2 * NOISE.position_mm


def test_robust_without_noise_estimates_the_scale():
    q = _random_q(NOMINAL, 60, seed=2)
    sim = simulate(REAL, q, JIG, NOISE, seed=102, outlier_fraction=0.05, outlier_mm=5.0)
    res = calibrate(NOMINAL, sim.measurements, robust="cauchy")
    assert set(np.flatnonzero(sim.gross)) <= set(res.outliers)
    assert len(res.outliers) <= 4
    assert res.sigma_scale == pytest.approx(0.02, rel=0.35)


def test_unknown_base_frame_from_tracker_positions():
    # The tracker measures in its own frame: the robot base sits 1.5 m away, turned by 30°.
    real = replace(REAL, base=Frame(1500.0, -700.0, 300.0, 1.0, -2.0, 30.0))
    q = _random_q(NOMINAL, 60, seed=7)
    ms = simulate_measurements(real, q, "position", NOISE, seed=8)
    res = calibrate(NOMINAL, ms, noise=NOISE)  # nominal base: identity
    assert {"base.x", "base.y", "base.rx", "base.ry"} <= set(res.parameters)
    assert {"base.z", "base.rz"} <= set(res.unidentifiable)  # absorbed by j1.d, j1.theta
    q_eval = _random_q(NOMINAL, 500, seed=97)
    err = _tcp_rms(res.model, real, q_eval)
    pred = _cramer_rao(real, ms, list(res.parameters), q_eval)
    assert err <= 1.5 * pred, (err, pred)
    # Axis 1 (the base z axis through the base origin) is recovered in the tracker frame; where
    # along it the base sits, and its turn about it, belong to j1.d and j1.theta.
    t_real = transform_from_frame(np.array(list(real.base.to_dict().values())))
    t_est = transform_from_frame(np.array(list(res.model.base.to_dict().values())))
    angle = np.degrees(np.arccos(np.clip(t_real[:3, 2] @ t_est[:3, 2], -1, 1)))
    assert angle < 0.01
    offset = t_est[:3, 3] - t_real[:3, 3]
    assert np.linalg.norm(offset - (offset @ t_real[:3, 2]) * t_real[:3, 2]) < 0.5


def test_identified_set_grows_at_the_estimate_when_the_criterion_says_so():
    # PUMA 560 (mdh): axes 2 and 3 parallel at nominal hide j2.d. A real robot whose α between
    # them is −3° with j2.d = 20 mm exposes it strongly once the first fit has moved there: the
    # re-fit with j2.d lowers BIC and is kept (issue 12: growth on evidence, not on rank).
    nominal, real = load_example("puma560", "nominal"), load_example("puma560", "real")
    joints = list(real.joints)
    joints[1] = replace(joints[1], d=20.0)
    joints[2] = replace(joints[2], alpha=-3.0)
    real = replace(real, joints=tuple(joints))
    q = _random_q(nominal, 80, seed=3)
    ms = simulate_measurements(real, q, "position", NOISE, seed=4)
    first = error_propagation(nominal, q, "position").E
    assert np.linalg.matrix_rank(first) == 26
    res = calibrate(nominal, ms, noise=NOISE)
    assert "j2.d" in res.parameters and len(res.parameters) == 27 and res.converged
    assert any("re-fitted" in w for w in res.warnings)
    assert [t.action for t in res.selection.trials] == ["start", "grow"]
    assert res.selection.trials[1].accepted
    assert set(res.parameters) | set(res.unidentifiable) == set(nominal.parameter_names())
    q_eval = _random_q(nominal, 500, seed=96)
    err = _tcp_rms(res.model, real, q_eval)
    pred = _cramer_rao(real, ms, list(res.parameters), q_eval)
    assert err <= 1.5 * pred, (err, pred)


def test_growth_the_data_do_not_support_is_tried_and_rejected():
    # The stock PUMA "real" robot: α between axes 2 and 3 is −0.29° and j2.d 1.7 mm, so j2.d is
    # identifiable at the estimate, but its column is nearly in the span of the others: the
    # re-fit lowers χ² by less than BIC's ln m, so the 26-parameter fit stays, converged, and is
    # as accurate as the Cramér–Rao figure of the grown set promises.
    nominal, real = load_example("puma560", "nominal"), load_example("puma560", "real")
    q = _random_q(nominal, 80, seed=3)
    ms = simulate_measurements(real, q, "position", NOISE, seed=4)
    res = calibrate(nominal, ms, noise=NOISE)
    grow = res.selection.trials[1]
    assert grow.action == "grow" and grow.changed == ("j2.d",) and not grow.accepted
    assert len(res.parameters) == 26 and res.converged
    q_eval = _random_q(nominal, 500, seed=96)
    err = _tcp_rms(res.model, real, q_eval)
    assert err <= _cramer_rao(real, ms, list(res.parameters) + ["j2.d"], q_eval)


def test_pose_measurements_identify_tool_orientation():
    q = _random_q(NOMINAL, 40, seed=6)
    ms = simulate_measurements(REAL, q, "pose", NOISE, seed=9)
    res = calibrate(NOMINAL, ms, noise=NOISE)
    assert {"tool.rx", "tool.ry", "tool.rz"} <= set(res.parameters)
    assert len(res.parameters) == 30
    assert res.model.tool.rx == pytest.approx(REAL.tool.rx, abs=0.05)
    # Orientation residuals: a few noise σ before → noise floor after.
    assert np.nanmax(res.orientation_before_deg) > 1.0
    assert np.sqrt(np.nanmean(res.orientation_after_deg**2)) < 3 * NOISE.orientation_deg
    assert 0.5 < res.reduced_chi2 < 1.6


def test_validation_rms_on_held_out_measurements(jig):
    ms, _ = jig
    q_val = _random_q(NOMINAL, 30, seed=21)
    val = simulate_measurements(REAL, q_val, "position", NOISE, seed=22)
    res = calibrate(NOMINAL, ms, noise=NOISE, validation=val)
    pos, _ = measurement_residuals(res.model, val)
    assert res.validation_rms_mm == pytest.approx(np.sqrt(np.mean(pos**2)))
    assert res.validation_rms_mm < 0.15 < 1.0 < res.validation_rms_before_mm
    assert calibrate(NOMINAL, ms, noise=NOISE).validation_rms_mm is None


def test_explicit_parameters_are_used_and_checked(jig):
    ms, _ = jig
    names = ["j2.a", "j3.d", "tool.x", "tool.y", "tool.z"]
    res = calibrate(NOMINAL, ms, parameters=names, noise=NOISE, robust="none")
    assert res.parameters == tuple(names) and len(res.estimates) == 5
    assert any("held at nominal" in w for w in res.warnings)
    assert any("residuals are" in w for w in res.warnings)  # 5 parameters cannot explain it all
    with pytest.raises(EstimationError, match=r"parameters: \['j2.d'\] cannot be identified"):
        calibrate(NOMINAL, ms, parameters=["j2.d", "j3.d", "tool.x"], noise=NOISE)
    with pytest.raises(EstimationError, match=r"parameters: unknown parameter name"):
        calibrate(NOMINAL, ms, parameters=["j9.d"])


def test_caller_mistakes_raise_estimation_error():
    ms = simulate_measurements(REAL, _random_q(NOMINAL, 5, 1), "x")
    with pytest.raises(EstimationError, match=r"measurements: 5 measurements give 5 rows"):
        calibrate(NOMINAL, ms, parameters=[f"j{i}.theta" for i in range(1, 7)])
    with pytest.raises(EstimationError, match=r"measurements: 5 measurements give 5 rows, no more"):
        calibrate(NOMINAL, ms)  # default set: 5 rows would "identify" 5 of the 27
    with pytest.raises(EstimationError, match="robust"):
        calibrate(NOMINAL, ms, robust="tukey")
    with pytest.raises(EstimationError, match="max_iterations"):
        calibrate(NOMINAL, ms, max_iterations=0)
    five = MeasurementSet(np.zeros((3, 5)), np.array(["x"] * 3), np.zeros((3, 6)))
    with pytest.raises(EstimationError, match=r"measurements\.q"):
        calibrate(NOMINAL, five)
    assert issubclass(EstimationError, ValueError)


def test_iteration_limit_is_a_result_not_an_error(jig):
    ms, _ = jig
    res = calibrate(NOMINAL, ms, noise=NOISE, max_iterations=1)
    assert not res.converged and res.status == "iteration_limit"
    assert res.iterations >= 1 and res.elapsed_s > 0


def test_residual_jacobian_is_the_derivative_of_the_residuals_for_every_kind():
    # The analytic E used as least_squares' Jacobian against central differences of the
    # residual rows, away from the nominal point (orientation rows included).
    from core.estimation import _Problem

    q = _random_q(NOMINAL, 10, seed=30)
    kinds = ["pose", "position", "x", "y", "z"] * 2
    ms = simulate_measurements(REAL, q, kinds, NOISE, seed=31)
    prob = _Problem(NOMINAL, ms, NOISE)
    names = NOMINAL.parameter_names()
    values = REAL.parameter_vector(prob.chain.names)
    analytic = prob.whitened_jacobian(prob.model_for(values), names)
    theta = values[[prob.index[n] for n in names]]
    numeric = np.empty_like(analytic)
    for k in range(len(names)):
        step = np.zeros_like(theta)
        step[k] = 1e-6
        plus = prob._raw(prob.values_for(names, theta + step, values)) / prob.sigma
        minus = prob._raw(prob.values_for(names, theta - step, values)) / prob.sigma
        numeric[:, k] = (plus - minus) / 2e-6
    # Position rows exactly; orientation rows: δφ's derivative equals E's δφ block up to
    # O(|δφ|) relative (the residuals here are noise-sized, ~1e-4 rad).
    pos = prob.row_comp < 3
    scale = np.abs(analytic).max(axis=1, keepdims=True)
    np.testing.assert_allclose(analytic[pos] / scale[pos], numeric[pos] / scale[pos], atol=1e-9)
    np.testing.assert_allclose(analytic[~pos] / scale[~pos], numeric[~pos] / scale[~pos], atol=1e-3)


def test_prismatic_dh_chain_is_recovered_from_noise_free_positions():
    # A 3R arm in standard DH on a vertical prismatic axis (q1 in mm): every error that the
    # positions see is found again, and the readings are never taken for degrees.
    from core.robot import Joint, RobotModel

    joints = (
        Joint(d=400, alpha=-90, type="prismatic", min=0, max=800),
        Joint(a=350, alpha=0),
        Joint(a=300, alpha=90),
        Joint(d=120),
    )
    nominal = RobotModel("lift", "dh", joints, tool=Frame(z=50))
    names = nominal.parameter_names()
    rng = np.random.default_rng(3)
    errors = 0.05 * rng.standard_normal(len(names))  # mm, or rad (about 3°)
    real = nominal.with_parameters(names, nominal.parameter_vector(names) + errors)
    limits = nominal.joint_limits_deg()
    q = rng.uniform(limits[:, 0], limits[:, 1], (60, nominal.n_joints))
    result = calibrate(nominal, simulate_measurements(real, q, "position"))
    assert result.rms_before_mm > 1.0 and result.rms_after_mm < 1e-6
    fresh = rng.uniform(limits[:, 0], limits[:, 1], (50, nominal.n_joints))
    err = tcp_positions(result.model, fresh) - tcp_positions(real, fresh)
    assert np.abs(err).max() < 1e-5
