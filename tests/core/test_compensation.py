"""Compensation against simulated ground truth: the real robot, driven by corrected commands."""

from dataclasses import replace

import numpy as np
import pytest

from core.compensation import CompensationError, compensate
from core.estimation import calibrate
from core.jacobian import error_propagation, pose_jacobian
from core.kinematics import tcp_frames, tcp_positions
from core.measurements import Noise
from core.observability import predicted_rms_mm
from core.robot import Joint, load_example
from core.simulation import simulate_measurements

NOMINAL = load_example("seed", "nominal")
REAL = load_example("seed", "real")
NOISE = Noise(position_mm=0.02, orientation_deg=0.01)


def _random_q(n, seed, shrink=1.0):
    lim = NOMINAL.joint_limits_deg() * shrink
    return np.random.default_rng(seed).uniform(lim[:, 0], lim[:, 1], (n, 6))


@pytest.fixture(scope="module")
def calibrated():
    q = _random_q(60, seed=0)
    ms = simulate_measurements(REAL, q, np.array(["x", "y", "z"] * 20), NOISE, seed=1)
    return ms, calibrate(NOMINAL, ms, noise=NOISE)


def test_real_robot_reaches_compensated_targets_at_the_noise_floor(calibrated):
    ms, res = calibrated
    q_cmd = _random_q(100, seed=5, shrink=0.9)
    targets = tcp_positions(NOMINAL, q_cmd)  # where the cell wants the TCP
    out = compensate(res.model, targets, q_nominal_deg=q_cmd)
    assert out.reachable.all() and out.within_limits.all() and out.status == "converged"
    assert out.residual_mm.max() <= 1e-3
    reached = tcp_positions(REAL, out.q_deg)
    rms = float(np.sqrt(np.mean(np.sum((reached - targets) ** 2, axis=1))))
    uncorrected = tcp_positions(REAL, q_cmd)
    rms_nominal = float(np.sqrt(np.mean(np.sum((uncorrected - targets) ** 2, axis=1))))
    # Noise floor of the estimate: the Cramér–Rao TCP error at the poses actually commanded.
    e_w = error_propagation(REAL, ms.q_deg, ms.kinds, list(res.parameters), NOISE).E
    j_eval, _ = pose_jacobian(REAL, out.q_deg, list(res.parameters), orientation=False)
    floor = predicted_rms_mm(e_w, j_eval)
    assert rms <= 1.5 * floor + 1e-3, (rms, floor)
    assert rms * 100 < rms_nominal, (rms, rms_nominal)
    # The corrections stay on the nominal command's branch: they are what the real robot itself
    # would need (its own compensation), to within the calibration's accuracy.
    np.testing.assert_allclose(out.correction_deg, out.q_deg - q_cmd)
    own = compensate(REAL, targets, q_nominal_deg=q_cmd)
    assert np.abs(out.q_deg - own.q_deg).max() < 0.5
    assert np.isnan(out.orientation_residual_deg).all()


def test_commands_on_the_same_model_need_no_correction():
    q_cmd = _random_q(20, seed=6)
    out = compensate(NOMINAL, q_nominal_deg=q_cmd, nominal=NOMINAL)
    np.testing.assert_allclose(out.q_deg, q_cmd, atol=1e-12)
    assert out.iterations == 0 and out.reachable.all()
    assert np.all(out.orientation_residual_deg < 1e-9)


def test_frame_targets_are_reached_in_position_and_orientation(calibrated):
    _, res = calibrated
    q_cmd = _random_q(50, seed=7, shrink=0.8)
    q_true = q_cmd + np.random.default_rng(8).normal(0.0, 2.0, q_cmd.shape)
    frames = tcp_frames(res.model, q_true)
    out = compensate(res.model, frames, q_nominal_deg=q_cmd)
    assert out.reachable.all()
    got = tcp_frames(res.model, out.q_deg)
    np.testing.assert_allclose(got[:, :3], frames[:, :3], atol=1e-3)
    assert out.orientation_residual_deg.max() <= 1e-4
    assert np.all(out.residual_mm <= 1e-3)


def test_nominal_commands_become_nominal_frames(calibrated):
    _, res = calibrated
    q_cmd = _random_q(40, seed=9, shrink=0.8)
    out = compensate(res.model, q_nominal_deg=q_cmd, nominal=NOMINAL)
    ok = out.reachable
    assert ok.sum() >= 30  # some frames near a singularity are out of this branch's reach
    want = tcp_frames(NOMINAL, q_cmd)
    got = tcp_frames(res.model, out.q_deg)
    np.testing.assert_allclose(got[ok, :3], want[ok, :3], atol=1e-3)
    # Unreached ones are flagged with their true residual, never reported as reached.
    np.testing.assert_allclose(
        out.residual_mm, np.linalg.norm(got[:, :3] - want[:, :3], axis=1), atol=1e-9
    )
    assert np.all(out.residual_mm[ok] <= 1e-3)
    if (~ok).any():
        assert out.status == "partial" and any("not reached" in w for w in out.warnings)


def test_unreachable_targets_are_flagged_not_hidden(calibrated):
    _, res = calibrated
    q_cmd = _random_q(4, seed=10, shrink=0.8)
    targets = tcp_positions(NOMINAL, q_cmd)
    targets[:2] += [3000.0, 0.0, 0.0]  # three metres beyond the arm
    out = compensate(res.model, targets, q_nominal_deg=q_cmd)
    assert list(out.reachable) == [False, False, True, True]
    assert np.all(out.residual_mm[:2] > 1000.0)
    np.testing.assert_allclose(
        out.residual_mm,
        np.linalg.norm(tcp_positions(res.model, out.q_deg) - targets, axis=1),
        atol=1e-9,
    )
    assert out.status == "partial" and any("[0, 1]" in w for w in out.warnings)


def test_solutions_outside_joint_limits_are_flagged_not_clipped():
    joints = list(NOMINAL.joints)
    joints[0] = Joint(**{**joints[0].__dict__, "min": -10.0, "max": 10.0})
    tight = replace(NOMINAL, joints=tuple(joints))
    q = np.array([[40.0, 10, 20, 30, 40, 50], [5.0, 10, 20, 30, 40, 50]])
    targets = tcp_positions(tight, q)
    out = compensate(tight, targets, q_nominal_deg=q + 0.5)
    assert out.reachable.all()
    assert list(out.within_limits) == [False, True]
    assert out.q_deg[0, 0] > 10.0  # the real answer, not a clipped one
    assert any("outside the joint limits" in w for w in out.warnings)


def test_targets_without_commands_use_several_starts(calibrated):
    _, res = calibrated
    q_true = _random_q(30, seed=11, shrink=0.7)
    frames = tcp_frames(res.model, q_true)
    out = compensate(res.model, frames, seed=0)
    assert out.reachable.mean() >= 0.9
    got = tcp_frames(res.model, out.q_deg)
    np.testing.assert_allclose(got[out.reachable, :3], frames[out.reachable, :3], atol=1e-3)
    assert np.isnan(out.correction_deg).all()
    assert any("starting configurations" in w for w in out.warnings)
    again = compensate(res.model, frames, seed=0)
    np.testing.assert_array_equal(again.q_deg, out.q_deg)


def test_caller_mistakes_name_the_field():
    q = _random_q(3, seed=12)
    with pytest.raises(CompensationError, match="targets: expected shape"):
        compensate(NOMINAL, np.zeros((3, 4)))
    with pytest.raises(CompensationError, match=r"targets\[1\]\[2\]: expected a finite"):
        compensate(NOMINAL, np.array([[0, 0, 0], [0, 0, np.nan]]))
    with pytest.raises(CompensationError, match="nominal: the nominal model is needed"):
        compensate(NOMINAL, q_nominal_deg=q)
    with pytest.raises(CompensationError, match="targets: give target"):
        compensate(NOMINAL)
    with pytest.raises(CompensationError, match=r"q: expected one command per target \(2\)"):
        compensate(NOMINAL, np.zeros((2, 3)), q_nominal_deg=q)
    with pytest.raises(CompensationError, match="q: expected 6 joint values"):
        compensate(NOMINAL, q_nominal_deg=np.zeros((2, 5)), nominal=NOMINAL)
    with pytest.raises(CompensationError, match="tolerance_mm"):
        compensate(NOMINAL, np.zeros((1, 3)), tolerance_mm=0)
    with pytest.raises(CompensationError, match="max_iterations"):
        compensate(NOMINAL, np.zeros((1, 3)), max_iterations=0)
    assert issubclass(CompensationError, ValueError)


def test_match_position_ignores_orientation_of_commands(calibrated):
    _, res = calibrated
    q_cmd = _random_q(40, seed=13, shrink=0.9)
    out = compensate(res.model, q_nominal_deg=q_cmd, nominal=NOMINAL, match="position")
    assert out.reachable.all() and np.isnan(out.orientation_residual_deg).all()
    np.testing.assert_allclose(
        tcp_positions(res.model, out.q_deg), tcp_positions(NOMINAL, q_cmd), atol=1e-3
    )
    with pytest.raises(CompensationError, match="match='pose' needs frames"):
        compensate(res.model, np.zeros((1, 3)), match="pose")
    with pytest.raises(CompensationError, match="match: expected"):
        compensate(res.model, np.zeros((1, 3)), match="both")


@pytest.mark.parametrize("name", ["puma560_track", "iiwa14"])
def test_mixed_and_urdf_chains_reach_the_nominal_frames(name):
    # A prismatic track (mm) and URDF joints: commands corrected so that the 'real' robot goes
    # where the nominal was commanded; the track reading is never shifted by whole turns.
    nominal, real = load_example(name), load_example(name, "real")
    # away from the wrist / elbow singularities at 0 (both arms), the track mid-way
    prismatic = nominal.prismatic()
    lo, hi = np.where(prismatic, 500.0, 15.0), np.where(prismatic, 1500.0, 40.0)
    q = np.random.default_rng(4).uniform(lo, hi, (20, nominal.n_joints))
    result = compensate(real, q_nominal_deg=q, nominal=nominal)
    assert result.reachable.all() and result.residual_mm.max() < 1e-3
    np.testing.assert_allclose(
        tcp_frames(real, result.q_deg)[:, :3], tcp_frames(nominal, q)[:, :3], atol=1e-3
    )
    change = np.abs(result.q_deg - q).max(axis=0)  # a correction, not another branch
    assert change[~prismatic].max() < 10.0 and np.all(change[prismatic] < 50.0)
