import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from core.frames import rotation_error_rad
from core.jacobian import error_propagation, joint_jacobian, pose_jacobian
from core.kinematics import forward_kinematics
from core.measurements import KIND_ROWS, KINDS, Noise
from core.robot import load_example
from tests.core.strategies import joint_readings, models


def numeric_blocks(model, q, h=1e-6):
    """Central finite differences of forward kinematics: (N, 6, L), every parameter."""
    names = model.parameter_names()
    x0 = model.parameter_vector(names)
    out = np.zeros((q.shape[0], 6, len(names)))
    for k in range(len(names)):
        xp, xm = x0.copy(), x0.copy()
        xp[k] += h
        xm[k] -= h
        tp = forward_kinematics(model.with_parameters(names, xp), q)
        tm = forward_kinematics(model.with_parameters(names, xm), q)
        out[:, :3, k] = (tp[:, :3, 3] - tm[:, :3, 3]) / (2 * h)
        out[:, 3:, k] = rotation_error_rad(tp[:, :3, :3], tm[:, :3, :3]) / (2 * h)
    return out


@given(models(), st.integers(0, 2**31))
def test_analytic_blocks_equal_central_differences(model, seed):
    q = joint_readings(model, 4, seed)
    J, _ = pose_jacobian(model, q)
    num = numeric_blocks(model, q)
    scale = max(1.0, float(np.abs(J).max()))
    assert np.abs(J - num).max() / scale < 1e-6


@given(
    models(max_joints=6),
    st.integers(0, 2**31),
    st.lists(st.sampled_from(KINDS), min_size=5, max_size=5),
)
def test_stacked_rows_follow_each_poses_kind(model, seed, kinds):
    q = joint_readings(model, 5, seed)
    J, _ = pose_jacobian(model, q)
    ep = error_propagation(model, q, kinds)
    expected = np.vstack([J[i, list(KIND_ROWS[k])] for i, k in enumerate(kinds)])
    np.testing.assert_allclose(ep.E, expected, rtol=0, atol=1e-9)
    assert list(ep.row_pose) == [i for i, k in enumerate(kinds) for _ in KIND_ROWS[k]]
    num = numeric_blocks(model, q)
    num_rows = np.vstack([num[i, list(KIND_ROWS[k])] for i, k in enumerate(kinds)])
    assert np.abs(ep.E - num_rows).max() / max(1.0, np.abs(ep.E).max()) < 1e-6


def test_parameter_subset_and_order_are_the_columns():
    model = load_example("seed", "real")
    q = joint_readings(model, 7, 1)
    names = ["tool.x", "j3.a", "base.rz", "j1.theta"]
    full = error_propagation(model, q, "pose")
    sub = error_propagation(model, q, "pose", names)
    cols = [model.parameter_names().index(n) for n in names]
    np.testing.assert_allclose(sub.E, full.E[:, cols], atol=1e-12)
    assert sub.parameters == tuple(names)


def test_whitening_divides_rows_by_sigma_in_internal_units():
    model = load_example("seed")
    q = joint_readings(model, 3, 2)
    raw = error_propagation(model, q, "pose")
    white = error_propagation(model, q, "pose", noise=Noise(position_mm=0.02, orientation_deg=0.1))
    sigma = np.where(raw.row_component < 3, 0.02, np.radians(0.1))
    np.testing.assert_allclose(white.E, raw.E / sigma[:, None], rtol=1e-12)


def test_unknown_kind_and_parameter_rejected_by_name():
    model = load_example("seed")
    with pytest.raises(ValueError, match="measure"):
        error_propagation(model, np.zeros((2, 6)), ["x", "w"])
    with pytest.raises(ValueError, match="tool.q"):
        error_propagation(model, np.zeros((2, 6)), "x", ["tool.q"])


@given(models(), st.integers(0, 2**31))
def test_joint_columns_equal_central_differences_in_joint_units(model, seed):
    # Per rad of a revolute joint, per mm of a prismatic one (readings are degrees / mm).
    q = joint_readings(model, 3, seed)
    J, _ = joint_jacobian(model, q)
    h = 1e-6
    step = h / model.joint_scale()  # h rad or h mm, in interface units
    for i in range(model.n_joints):
        qp, qm = q.copy(), q.copy()
        qp[:, i] += step[i]
        qm[:, i] -= step[i]
        tp, tm = forward_kinematics(model, qp), forward_kinematics(model, qm)
        num_pos = (tp[:, :3, 3] - tm[:, :3, 3]) / (2 * h)
        num_ori = rotation_error_rad(tp[:, :3, :3], tm[:, :3, :3]) / (2 * h)
        scale = max(1.0, float(np.abs(J).max()))
        assert np.abs(J[:, :3, i] - num_pos).max() / scale < 1e-6
        assert np.abs(J[:, 3:, i] - num_ori).max() / scale < 1e-6


@given(models(conventions=("dh", "dh_hayati", "mdh")), st.integers(0, 2**31))
def test_prismatic_joint_column_is_its_d_column(model, seed):
    # A prismatic reading adds to d: its joint column equals the j{i}.d parameter column.
    q = joint_readings(model, 3, seed)
    J, _ = joint_jacobian(model, q)
    for i in np.flatnonzero(model.prismatic()):
        P, _ = pose_jacobian(model, q, [f"j{i + 1}.d"])
        np.testing.assert_allclose(J[:, :, i], P[:, :, 0], atol=1e-9)


def test_urdf_parameter_columns_are_the_rpy_angles_themselves():
    # j2.ry of the iiwa is 0 between rx = 90° and rz = 180°: the column is the derivative with
    # respect to that written number (a constant alignment element has no column).
    from core.urdf import load_urdf_file

    model = load_urdf_file("core/data/iiwa14.urdf")
    q = joint_readings(model, 4, 5)
    names = ["j2.rx", "j2.ry", "j2.rz", "j5.ry", "j3.y"]
    J, _ = pose_jacobian(model, q, names)
    num = numeric_blocks(model, q)
    cols = [model.parameter_names().index(n) for n in names]
    np.testing.assert_allclose(J, num[:, :, cols], atol=1e-5)
