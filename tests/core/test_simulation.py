import numpy as np
import pytest

from core.frames import matrix_from_rpy_rad, rotation_error_rad
from core.kinematics import tcp_frames
from core.measurement_set import MeasurementError, MeasurementSet
from core.measurements import Noise
from core.robot import load_example
from core.simulation import simulate, simulate_measurements

REAL = load_example("seed", "real")


def _q(n, seed=0):
    lim = REAL.joint_limits_deg()
    return np.random.default_rng(seed).uniform(lim[:, 0], lim[:, 1], (n, 6))


def test_noise_free_values_are_the_real_tcp_by_kind():
    q = _q(5)
    kinds = ["pose", "position", "x", "y", "z"]
    ms = simulate_measurements(REAL, q, kinds)
    frames = tcp_frames(REAL, q)
    np.testing.assert_allclose(ms.values[0], frames[0], atol=1e-9)
    np.testing.assert_allclose(ms.values[1, :3], frames[1, :3], atol=1e-9)
    for i, coord in ((2, 0), (3, 1), (4, 2)):
        assert ms.values[i, 0] == pytest.approx(frames[i, coord], abs=1e-9)
    # Unused columns are NaN.
    assert np.isnan(ms.values[1, 3:]).all() and np.isnan(ms.values[2:, 1:]).all()


def test_noise_statistics_match_sigma():
    q = _q(4000, seed=1)
    noise = Noise(position_mm=0.05, orientation_deg=0.02)
    sim = simulate(REAL, q, "pose", noise, seed=3)
    dpos = sim.measurements.values[:, :3] - sim.exact.values[:, :3]
    assert np.std(dpos) == pytest.approx(0.05, rel=0.05)
    assert abs(np.mean(dpos)) < 0.005
    r_meas = matrix_from_rpy_rad(np.radians(sim.measurements.values[:, 3:]))
    r_true = matrix_from_rpy_rad(np.radians(sim.exact.values[:, 3:]))
    dphi = rotation_error_rad(r_meas, r_true)
    assert np.degrees(np.std(dphi, axis=0)) == pytest.approx([0.02] * 3, rel=0.08)


def test_same_seed_same_measurements_and_different_seed_differs():
    q = _q(10)
    a = simulate_measurements(REAL, q, "x", Noise(0.1), seed=5)
    b = simulate_measurements(REAL, q, "x", Noise(0.1), seed=5)
    c = simulate_measurements(REAL, q, "x", Noise(0.1), seed=6)
    np.testing.assert_array_equal(a.values, b.values)
    assert not np.allclose(a.values[:, 0], c.values[:, 0])


def test_gross_errors_have_the_size_asked_for():
    q = _q(100)
    kinds = np.array(["x", "y", "z", "position"] * 25)
    sim = simulate(REAL, q, kinds, None, seed=2, outlier_fraction=0.1, outlier_mm=5.0)
    assert sim.gross.sum() == 10
    diff = np.nan_to_num(sim.measurements.values - sim.exact.values)[:, :3]
    size = np.linalg.norm(diff, axis=1)
    np.testing.assert_allclose(size[sim.gross], 5.0, atol=1e-9)
    np.testing.assert_allclose(size[~sim.gross], 0.0, atol=1e-12)


def test_bad_inputs_name_the_field():
    with pytest.raises(ValueError, match="outlier_fraction"):
        simulate_measurements(REAL, _q(3), "x", outlier_fraction=2.0)
    with pytest.raises(ValueError, match=r"measure\[1\]"):
        simulate_measurements(REAL, _q(3), ["x", "w", "y"])


def test_measurement_set_from_lists_validates_with_field_names():
    ms = MeasurementSet.from_lists([[0] * 6, [1] * 6], ["x", "position"], [1.5, [1, 2, 3]])
    assert ms.value_list(0) == [1.5] and ms.value_list(1) == [1.0, 2.0, 3.0]
    assert ms.n_measurements == 2 and ms.n_joints == 6
    with pytest.raises(
        MeasurementError,
        match=r"measurements\[1\]\.value: expected 3 numbers "
        r"for 'position', got 1",
    ):
        MeasurementSet.from_lists([[0] * 6, [0] * 6], ["x", "position"], [1.0, [2.0]])
    with pytest.raises(MeasurementError, match=r"measurements\[0\]\.measure"):
        MeasurementSet.from_lists([[0] * 6], ["height"], [1.0])
    with pytest.raises(MeasurementError, match=r"measurements\[1\]\.q: expected 6"):
        MeasurementSet.from_lists([[0] * 6, [0] * 5], "x", [1.0, 2.0])
    with pytest.raises(MeasurementError, match=r"measurements\[0\]\.value\[0\]: expected a finite"):
        MeasurementSet.from_lists([[0] * 6], "x", [float("nan")])
    with pytest.raises(MeasurementError, match=r"measurements\[0\]\.q\[2\]"):
        MeasurementSet.from_lists([[0, 0, "a", 0, 0, 0]], "x", [1.0])
    with pytest.raises(MeasurementError, match="at least one"):
        MeasurementSet.from_lists([], "x", [])


def test_measurement_set_is_read_only_and_subsets():
    ms = simulate_measurements(REAL, _q(6), ["x", "y", "z", "x", "y", "z"])
    with pytest.raises(ValueError):
        ms.values[0, 0] = 1.0
    one = MeasurementSet(np.zeros((2, 6)), "x", np.zeros((2, 6)))
    assert list(one.kinds) == ["x", "x"] and np.isnan(one.values[:, 1:]).all()
    sub = ms.subset([4, 1])
    assert list(sub.kinds) == ["y", "y"]
    np.testing.assert_array_equal(sub.q_deg, ms.q_deg[[4, 1]])


def test_perturbed_robot_moves_each_parameter_by_its_sigma():
    """Lengths shift by ~length_mm, angles by ~angle_deg (checked over many parameters by their
    sample spread), reproducibly, and the nominal's limits and name stay recognisable."""
    from core.robot import ANGLE_FIELDS
    from core.simulation import Perturbation, perturbed_robot

    nominal = load_example("ur10")
    spec = Perturbation(length_mm=2.0, angle_deg=0.5, seed=4)
    real = perturbed_robot(nominal, spec)
    names = nominal.parameter_names()
    delta = real.parameter_vector(names) - nominal.parameter_vector(names)
    angle = np.array([n.partition(".")[2] in ANGLE_FIELDS for n in names])
    assert 1.0 < np.std(delta[~angle]) < 3.0
    assert 0.25 < np.degrees(np.std(delta[angle])) < 0.75
    assert real == perturbed_robot(nominal, spec) and real != perturbed_robot(
        nominal, Perturbation(2.0, 0.5, seed=5)
    )
    np.testing.assert_array_equal(real.joint_limits_deg(), nominal.joint_limits_deg())
    assert "perturbed" in real.name
    only = perturbed_robot(nominal, spec, parameters=["j2.a"])
    changed = only.parameter_vector(names) != nominal.parameter_vector(names)
    assert [n for n, c in zip(names, changed, strict=True) if c] == ["j2.a"]
    with pytest.raises(ValueError, match="length_mm"):
        perturbed_robot(nominal, Perturbation(length_mm=-1.0))
