"""Model selection: BIC/AIC by formula, growth and drops decided by the criterion on a toy
regression with known truth, and the UR10 TCP-on-axis case of issue 12."""

import math
from dataclasses import replace

import numpy as np
import pytest

from core.estimation import calibrate
from core.kinematics import tcp_positions
from core.measurements import Noise
from core.model_selection import FitSummary, information_criterion, select_model
from core.robot import Frame, load_example
from core.simulation import simulate_measurements

#: Issue 12 acceptance: the default validates within this factor of the best fixed set.
ACCEPTANCE_FACTOR = 1.05


def test_information_criteria_are_the_textbook_formulas():
    assert information_criterion(120.0, 150, 25, True, "bic") == pytest.approx(
        120 + 25 * math.log(150)
    )
    assert information_criterion(120.0, 150, 25, True, "aic") == pytest.approx(120 + 50)
    assert information_criterion(0.3, 150, 25, False, "bic") == pytest.approx(
        150 * math.log(0.3 / 150) + 25 * math.log(150)
    )


def _toy(truth, sigma=0.1, n=200, seed=0):
    """Polynomial regression y = Σ c_k x^k + noise; parameters 'c0' … 'c5'."""
    rng = np.random.default_rng(seed)
    x = rng.uniform(-1, 1, n)
    y = np.polyval(truth[::-1], x) + rng.normal(0, sigma, n)
    basis = {f"c{k}": x**k for k in range(6)}

    def fit(names, previous):
        a = np.column_stack([basis[n] for n in names]) / sigma
        coef, *_ = np.linalg.lstsq(a, y / sigma, rcond=None)
        r = y / sigma - a @ coef
        return FitSummary(
            tuple(names), float(r @ r), n, True, 1, coef, np.linalg.inv(a.T @ a), coef
        )

    def grow(summary):
        k = len(summary.names)
        return [f"c{k}"] if k < 6 else []

    return fit, grow


def test_growth_is_kept_while_the_criterion_falls_and_stops_after():
    fit, grow = _toy([0.5, -1.0, 2.0])  # a true quadratic
    sel = select_model(["c0", "c1"], fit, grow, sigma_known=True)
    assert sel.names == ("c0", "c1", "c2")
    assert [(t.action, t.changed, t.accepted) for t in sel.trials] == [
        ("start", ("c0", "c1"), True),
        ("grow", ("c2",), True),
        ("grow", ("c3",), False),
    ]
    assert "rejected" in sel.describe() and sel.status == "converged"


def test_drops_remove_coefficients_the_data_do_not_need():
    fit, grow = _toy([0.5, 0.0, 2.0, 0.0, 0.0, 0.0])  # c1, c3.. are zero
    names = [f"c{k}" for k in range(6)]
    sel = select_model(names, fit, lambda s: [], sigma_known=True, drop=True)
    assert set(sel.names) == {"c0", "c2"}
    assert sel.trials[1].action == "drop" and sel.trials[1].accepted
    kept = select_model(names, fit, lambda s: [], sigma_known=True, drop=True, keep=["c1"])
    assert "c1" in kept.names


def test_unconverged_growth_is_rejected():
    fit, grow = _toy([0.5, -1.0, 2.0])

    def flaky(names, previous):
        out = fit(names, previous)
        return replace(out, converged=len(names) < 3)

    sel = select_model(["c0", "c1"], flaky, grow, sigma_known=True)
    assert sel.names == ("c0", "c1") and sel.status == "converged"
    assert not sel.trials[1].converged and not sel.trials[1].accepted


def ur10_tcp_on_axis(seed):
    """FIGAROH's synthetic case (issue 12): UR10 with the TCP at the last axis' flange
    (tool = identity), 50 random positions, σ 0.1 mm; TCP error on 500 fresh poses."""
    nominal = replace(load_example("ur10", "nominal"), tool=Frame())
    real = replace(load_example("ur10", "real"), tool=Frame())
    noise = Noise(position_mm=0.1)
    lim = nominal.joint_limits_deg()
    rng = np.random.default_rng(seed)
    q = rng.uniform(lim[:, 0], lim[:, 1], (50, 6))
    q_val = rng.uniform(lim[:, 0], lim[:, 1], (500, 6))
    ms = simulate_measurements(real, q, "position", noise, seed=100 + seed)
    p_real = tcp_positions(real, q_val)

    def validation_mm(model):
        return float(np.sqrt(np.mean(np.sum((tcp_positions(model, q_val) - p_real) ** 2, 1))))

    default = calibrate(nominal, ms, noise=noise)
    figures = {
        "identifiable at nominal": validation_mm(
            calibrate(
                nominal, ms, parameters=list(default.selection.trials[0].changed), noise=noise
            ).model
        ),
        # The earlier default: every identifiable addition (j5.a, j5.alpha), rank only.
        "grown at the estimate": validation_mm(
            calibrate(nominal, ms, noise=noise, criterion="rank").model
        ),
    }
    return default, validation_mm(default.model), figures


@pytest.mark.parametrize("seed", [0, 4])
def test_ur10_tcp_on_axis_default_converges_and_validates_near_the_best_fixed_set(seed):
    default, figure, fixed = ur10_tcp_on_axis(seed)
    assert default.converged and default.status == "converged"
    assert len(default.parameters) == 25  # j5.a, j5.alpha tried and rejected by BIC
    grow = default.selection.trials[1]
    assert grow.action == "grow" and set(grow.changed) == {"j5.a", "j5.alpha"}
    assert not grow.accepted
    assert figure <= ACCEPTANCE_FACTOR * min(fixed.values()), (figure, fixed)
