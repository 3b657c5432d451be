"""The linearized fast path: core.estimation's residual sign, one Gauss–Newton step per subset
against calibrate, against the simulated truth, and its contracts."""

from __future__ import annotations

import numpy as np
import pytest

from core.errors import EstimationError
from core.estimation import calibrate, measurement_residuals
from core.identifiability import identify
from core.jacobian import error_propagation
from core.kinematics import tcp_positions
from core.linearized import (
    SubsetCalibration,
    calibrate_subsets,
    gauss_newton_subset,
    linearize,
    residual_rows,
)
from core.measurements import Noise, row_layout
from core.robot import ANGLE_FIELDS, load_example
from core.simulation import simulate_measurements
from core.vocabulary import STATUSES, Outcome

NOMINAL = load_example("seed")
REAL = load_example("seed", "real")
NOISE = Noise(position_mm=0.02, orientation_deg=0.01)
#: A jig pool: 180 poses, one coordinate each (x, y, z cycling), as the seed's study.
POOL_SIZE = 180
JIG = np.array(["x", "y", "z"] * (POOL_SIZE // 3))


def _random_q(n, seed):
    lim = NOMINAL.joint_limits_deg()
    return np.random.default_rng(seed).uniform(lim[:, 0], lim[:, 1], (n, NOMINAL.n_joints))


def _tcp_rms(model, q):
    return _tcp_rms_to(model, REAL, q)


def _tcp_rms_to(model, truth, q):
    d = tcp_positions(model, q) - tcp_positions(truth, q)
    return float(np.sqrt(np.mean(np.sum(d**2, axis=1))))


def _subsets(size, count, seed):
    rng = np.random.default_rng(seed)
    return np.sort([rng.choice(POOL_SIZE, size, replace=False) for _ in range(count)], axis=1)


@pytest.fixture(scope="module")
def pool():
    q = _random_q(POOL_SIZE, 7)
    ep = error_propagation(NOMINAL, q, JIG)
    names = list(identify(ep.E, ep.parameters).identifiable)
    return q, names


@pytest.mark.parametrize("kind", ["x", "y", "z", "position", "pose"])
def test_residual_rows_are_model_minus_measured(kind):
    """Zero at the truth; f(θ) − y ≈ −E·(θ_real − θ) to first order, for every kind; the norms
    per measurement are core.estimation.measurement_residuals'."""
    q = _random_q(12, 1)
    names = ["j2.a", "j3.d", "j2.theta", "j4.alpha", "tool.z"]
    truth = NOMINAL.with_parameters(names, NOMINAL.parameter_vector(names) + 1e-6)
    meas = simulate_measurements(truth, q, kind)
    assert np.abs(residual_rows(truth, meas)).max() < 1e-10
    r = residual_rows(NOMINAL, meas)
    ep = error_propagation(NOMINAL, q, kind, names)
    row_pose, row_comp = row_layout(meas.kinds)
    assert np.array_equal(row_pose, ep.row_pose) and np.array_equal(row_comp, ep.row_component)
    lin = -ep.E @ np.full(len(names), 1e-6)
    assert np.allclose(r, lin, rtol=0, atol=1e-3 * np.abs(lin).max())
    pos, ori = measurement_residuals(NOMINAL, meas)
    position = row_comp < 3
    norms = np.sqrt(np.bincount(row_pose[position], r[position] ** 2, minlength=len(q)))
    assert np.allclose(pos, norms, rtol=1e-12, atol=1e-15)
    if kind == "pose":
        angle = np.sqrt(np.bincount(row_pose[~position], r[~position] ** 2, minlength=len(q)))
        assert np.allclose(ori, np.degrees(angle), rtol=1e-9, atol=1e-12)


def test_steps_match_calibrate_subset_by_subset(pool):
    """One step from the pool's estimate is calibrate's optimum within a few per cent of the
    TCP error, and within a tenth of a standard error in every parameter."""
    q, names = pool
    meas = simulate_measurements(REAL, q, JIG, noise=NOISE, seed=5)
    fit = calibrate(NOMINAL, meas, parameters=names, noise=NOISE, robust="none")
    lin = linearize(fit.model, meas, names, NOISE)
    subsets = list(_subsets(60, 3, 2)) + list(_subsets(120, 3, 3))  # sizes may differ
    steps = calibrate_subsets(lin, subsets + [np.arange(POOL_SIZE)])
    assert steps.status == "converged" and steps.iterations == 1 and not steps.warnings
    assert steps.theta.shape == (len(subsets) + 1, len(names))
    for k, subset in enumerate(subsets):
        ref = calibrate(NOMINAL, meas.subset(subset), parameters=names, noise=NOISE, robust="none")
        fast = steps.model(k)
        assert _tcp_rms(fast, q) == pytest.approx(_tcp_rms(ref.model, q), rel=0.03)
        std = np.sqrt(np.diag(ref.covariance))
        exact = ref.model.parameter_vector(names)
        assert np.all(np.abs(steps.theta[k] - exact) < 0.1 * std), names
    # On the whole pool the step from its own optimum is (numerically) zero.
    assert np.abs(steps.delta[-1]).max() < 1e-6 * np.abs(lin.theta).max()
    one = gauss_newton_subset(lin, subsets[0]).parameter_vector(names)
    assert np.allclose(one, steps.theta[0], rtol=1e-12, atol=1e-15)  # via degrees and back


def test_step_recovers_the_truth(pool):
    """Noise-free data of a known truth, linearized at a start off it: one step lands on the
    truth to second order (TCP error ≤ 1 % of the start's; a 10× smaller offset, ~100× smaller
    error)."""
    q, names = pool
    rng = np.random.default_rng(4)
    scale = np.where([n.split(".")[1] in ANGLE_FIELDS for n in names], np.radians(0.5), 0.5)
    theta_true = NOMINAL.parameter_vector(names) + rng.normal(size=len(names)) * scale
    truth = NOMINAL.with_parameters(names, theta_true)
    meas = simulate_measurements(truth, q, JIG)
    offset = 1e-3 * rng.normal(size=len(names))
    subsets = _subsets(90, 4, 6)

    def tcp_errors(step):
        start = truth.with_parameters(names, theta_true + step * offset)
        steps = calibrate_subsets(linearize(start, meas, names, NOISE), subsets)
        after = [_tcp_rms_to(steps.model(k), truth, q) for k in range(len(subsets))]
        return _tcp_rms_to(start, truth, q), np.array(after)

    before, after = tcp_errors(1.0)
    assert after.max() < 1e-2 * before, (before, after)
    _, after_small = tcp_errors(0.1)
    assert np.all(after / after_small > 30), after / after_small


def test_step_error_has_the_least_squares_covariance(pool):
    """At the truth the step error is pinv(E_S)·noise: its whitened χ² averages L (σ known)."""
    q, names = pool
    subset = _subsets(60, 1, 8)[0]
    chi2 = []
    for k in range(200):
        meas = simulate_measurements(REAL, q, JIG, noise=NOISE, seed=100 + k)
        lin = linearize(REAL, meas, names, NOISE)
        steps = calibrate_subsets(lin, [subset])
        rows = np.flatnonzero(np.isin(lin.row_pose, subset))
        info = lin.E_w[rows].T @ lin.E_w[rows]  # C⁻¹ of the subset's estimate
        chi2.append(steps.delta[0] @ info @ steps.delta[0])
    # Mean of 200 χ²_L draws: standard error sqrt(2L/200) ≈ 0.5 for L ≈ 25.
    assert np.mean(chi2) == pytest.approx(len(names), abs=4 * np.sqrt(2 * len(names) / 200))


def test_rank_deficient_subset_is_partial_and_bad_indices_are_refused(pool):
    q, names = pool
    meas = simulate_measurements(REAL, q, JIG, noise=NOISE, seed=1)
    lin = linearize(NOMINAL, meas, names, NOISE)
    steps = calibrate_subsets(lin, [np.arange(60), np.arange(5)])
    assert isinstance(steps, SubsetCalibration) and isinstance(steps, Outcome)
    assert steps.status == "partial" and steps.status in STATUSES
    assert list(steps.rank) == [len(names), 5]
    assert "subsets[1]" in steps.warnings[0]
    with pytest.raises(EstimationError) as err:
        calibrate_subsets(lin, [np.arange(10), np.array([0, POOL_SIZE])])
    assert err.value.field == "subsets[1]"
    with pytest.raises(EstimationError) as err:
        calibrate_subsets(lin, [np.array([], dtype=int)])
    assert err.value.field == "subsets[0]"
    with pytest.raises(EstimationError) as err:
        linearize(NOMINAL, meas.values, names, NOISE)
    assert err.value.field == "measurements"
