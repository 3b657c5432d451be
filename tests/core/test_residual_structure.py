"""Residual-structure tests: pure noise passes, a bias or a joint trend is found."""

import numpy as np

from core.residual_structure import residual_structure, signed_position_residuals
from core.robot import load_example
from core.simulation import simulate_measurements

RNG = np.random.default_rng(5)
Q = RNG.uniform(-150, 150, (200, 6))


def test_noise_shows_no_structure():
    for seed in range(5):
        r = np.random.default_rng(seed).normal(0, 0.02, (200, 3))
        s = residual_structure(r, Q)
        assert s.biases == () and s.trends == (), seed
        assert s.tests == 3 * (1 + 6)


def test_bias_on_one_axis_is_found():
    r = np.random.default_rng(1).normal(0, 0.02, (200, 3))
    r[:, 1] += 0.01  # half a σ along y
    s = residual_structure(r, Q)
    assert [b.axis for b in s.biases] == ["y"]
    assert abs(s.biases[0].mean_mm - 0.01) < 0.005
    assert s.trends == ()


def test_trend_with_a_joint_is_found():
    r = np.random.default_rng(2).normal(0, 0.02, (200, 3))
    r[:, 2] += 0.0004 * Q[:, 3]  # up to 0.06 mm over ±150°
    s = residual_structure(r, Q)
    assert [(t.axis, t.joint) for t in s.trends] == [("z", 4)]
    assert s.biases == ()


def test_unmeasured_coordinates_are_nan_and_skipped():
    model = load_example("seed")
    kinds = np.array(["x", "z", "position", "pose"] * 5)
    q = Q[:20]
    ms = simulate_measurements(model, q, kinds)
    r = signed_position_residuals(model, ms)
    assert np.isnan(r[0, 1:]).all() and np.isnan(r[1, :2]).all()
    assert np.nanmax(np.abs(r)) < 1e-9
    shifted = simulate_measurements(model, q, kinds)
    vals = shifted.values.copy()
    vals[:, 0] -= 1.0  # every measured first value 1 mm lower: model − measured = +1
    r2 = signed_position_residuals(model, type(ms)(q, kinds, vals))
    assert np.allclose(r2[0, 0], 1.0) and np.allclose(r2[1, 2], 1.0)
    assert np.allclose(r2[2], [1.0, 0.0, 0.0], atol=1e-9)
