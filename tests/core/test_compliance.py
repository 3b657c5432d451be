from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from core.compliance import (
    GRAVITY_M_S2,
    LinkMass,
    Payload,
    check_compliance,
    check_loads,
    compliance_error_propagation,
    compliance_names,
    deflected_forward_kinematics,
    deflected_q_deg,
    gravity_torques,
    loads_from_payloads,
)
from core.errors import InputError, MeasurementError, ModelError
from core.frames import rotation_error_rad
from core.identifiability import identify
from core.jacobian import error_propagation
from core.kinematics import forward_kinematics, tcp_positions
from core.measurements import KIND_ROWS, KINDS
from core.robot import Frame, Joint, RobotModel, load_example
from tests.core.strategies import joint_readings, models

#: A PUMA-like joint compliance, rad/(N·m) (10 µrad/(N·m)).
TYPICAL_C = 1e-5


def _random_loads(model, n, seed, with_links=False):
    rng = np.random.default_rng(seed)
    links = ()
    if with_links:
        links = tuple(
            LinkMass(i + 1, float(rng.uniform(0, 20)), tuple(rng.uniform(-200, 200, 3)))
            for i in range(model.n_joints)
        )
    gravity = rng.normal(size=3)
    return check_loads(rng.uniform(0, 15, n), n, rng.uniform(-100, 100, (n, 3)), gravity, links)


@settings(max_examples=40, deadline=None)
@given(models(), st.integers(0, 2**31), st.lists(st.sampled_from(KINDS), min_size=4, max_size=4))
def test_compliance_columns_equal_finite_differences_of_the_deflected_fk(model, seed, kinds):
    q = joint_readings(model, 4, seed)
    loads = _random_loads(model, 4, seed, with_links=bool(seed % 2))
    revolute = np.flatnonzero(~model.prismatic())
    c = np.zeros(model.n_joints)  # prismatic joints have no compliance
    c[revolute] = np.random.default_rng(seed + 1).uniform(0, 2 * TYPICAL_C, revolute.size)
    ep = compliance_error_propagation(model, q, c, loads, kinds, parameters=[])
    assert ep.parameters == tuple(f"j{i + 1}.compliance" for i in revolute)
    assert ep.parameters == tuple(compliance_names(model))
    h = 1e-8
    num = np.zeros((4, 6, revolute.size))
    for col, i in enumerate(revolute):
        cp, cm = c.copy(), c.copy()
        cp[i] += h
        cm[i] -= h
        tp = deflected_forward_kinematics(model, q, cp, loads)
        tm = deflected_forward_kinematics(model, q, cm, loads)
        num[:, :3, col] = (tp[:, :3, 3] - tm[:, :3, 3]) / (2 * h)
        num[:, 3:, col] = rotation_error_rad(tp[:, :3, :3], tm[:, :3, :3]) / (2 * h)
    expected = np.vstack([num[p, list(KIND_ROWS[k])] for p, k in enumerate(kinds)])
    assert ep.E.shape == expected.shape
    scale = max(1.0, float(np.abs(expected).max(initial=0.0)))
    assert np.abs(ep.E - expected).max(initial=0.0) / scale < 1e-5


@settings(max_examples=40, deadline=None)
@given(models(), st.integers(0, 2**31))
def test_gravity_torques_are_the_gradient_of_the_weights_work(model, seed):
    """τ_i = ∂(Σ F·p)/∂q_i, by central differences of forward kinematics of each loaded point
    (N·m per rad for a revolute joint, N per mm of a prismatic one)."""
    n = 3
    q = joint_readings(model, n, seed)
    loads = _random_loads(model, n, seed, with_links=True)
    tau = gravity_torques(model, q, loads)
    force = GRAVITY_M_S2 * loads.gravity  # N per kg

    def work(q_deg):
        t = forward_kinematics(model, q_deg)
        payload = t[:, :3, 3] + np.einsum("nij,nj->ni", t[:, :3, :3], loads.com_mm)
        total = loads.mass_kg * (payload @ force)
        for m in loads.links:
            body = replace(model, joints=model.joints[: m.link], tool=Frame())
            tb = forward_kinematics(body, q_deg[:, : m.link])
            point = tb[:, :3, 3] + tb[:, :3, :3] @ np.array(m.com_mm)
            total = total + m.mass_kg * (point @ force)
        return total  # N·mm

    num = np.zeros_like(tau)
    for i in range(model.n_joints):
        # F·p is linear in a prismatic reading (any step is exact); 1e-4° balances rounding
        # against truncation for a revolute one.
        h = 1.0 if model.joints[i].prismatic else 1e-4
        qp, qm = q.copy(), q.copy()
        qp[:, i] += h
        qm[:, i] -= h
        if model.joints[i].prismatic:  # N·mm per mm: N
            num[:, i] = (work(qp) - work(qm)) / (2 * h)
        else:  # N·mm per rad → N·m
            num[:, i] = (work(qp) - work(qm)) / (2 * np.radians(h)) / 1000.0
    assert np.abs(tau - num).max() / max(1.0, float(np.abs(tau).max())) < 1e-6


def _planar_2r(l1_mm=400.0, l2_mm=300.0, convention="dh_hayati"):
    """Joint axes horizontal (base turned 90° about x: z₁ = −y), links along x at q = 0."""
    joints = (Joint(a=l1_mm), Joint(a=l2_mm))
    return RobotModel("2r", convention, joints, base=Frame(rx=90.0))


def test_planar_2r_arm_held_horizontal_carries_m_g_l():
    model = _planar_2r()
    m = 10.0
    tau = gravity_torques(model, np.zeros((1, 2)), check_loads(m, 1))
    # Positive q turns about −y, lifting the tip; the weight pushes it down: τ < 0.
    np.testing.assert_allclose(tau[0], [-m * 9.81 * 0.7, -m * 9.81 * 0.3], rtol=1e-12)
    # Pointing straight up (q1 = 90°), the weight has no lever.
    up = gravity_torques(model, np.array([[90.0, 0.0]]), check_loads(m, 1))
    np.testing.assert_allclose(up[0], [0.0, 0.0], atol=1e-9)
    # The arm's own weight: a 5 kg link 1 with its centre 200 mm along it adds 5·g·0.2 to τ1.
    own = check_loads(0.0, 1, links=[LinkMass(1, 5.0, (-200.0, 0.0, 0.0))])
    np.testing.assert_allclose(
        gravity_torques(model, np.zeros((1, 2)), own)[0], [-5 * 9.81 * 0.2, 0.0], atol=1e-12
    )


def test_planar_2r_tip_sags_by_compliance_times_torque():
    model = _planar_2r()
    c = np.array([10e-6, 20e-6])  # rad/(N·m)
    loads = check_loads(10.0, 1)
    sag = (
        tcp_positions(model, np.zeros((1, 2)))[0, 2]
        - (deflected_forward_kinematics(model, np.zeros((1, 2)), c, loads)[0, 2, 3])
    )
    dq = c * 10.0 * 9.81 * np.array([0.7, 0.3])
    expected = 400.0 * np.sin(dq[0]) + 300.0 * np.sin(dq.sum())
    np.testing.assert_allclose(sag, expected, rtol=1e-9)


def test_zero_compliance_or_no_payload_is_the_rigid_robot():
    model = load_example("puma560", "real")
    q = joint_readings(model, 5, 3)
    rigid = forward_kinematics(model, q)
    c = np.full(6, TYPICAL_C)
    np.testing.assert_array_equal(
        deflected_forward_kinematics(model, q, np.zeros(6), check_loads(10.0, 5)), rigid
    )
    np.testing.assert_array_equal(
        deflected_forward_kinematics(model, q, c, check_loads(0, 5)), rigid
    )


def test_geometric_columns_are_the_rigid_ones_at_the_deflected_pose():
    model = load_example("puma560")
    q = joint_readings(model, 6, 4)
    c = np.full(6, TYPICAL_C)
    loads = check_loads(10.0, 6)
    ep = compliance_error_propagation(model, q, c, loads, "pose")
    assert ep.E.shape == (36, len(model.parameter_names()) + 6)
    assert ep.parameters[-6:] == tuple(f"j{i}.compliance" for i in range(1, 7))
    rigid = error_propagation(model, deflected_q_deg(model, q, c, loads), "pose")
    np.testing.assert_allclose(ep.E[:, :-6], rigid.E, atol=1e-12)


def test_vertical_first_axis_and_payload_on_the_last_axis_leave_j1_and_j6_unidentifiable():
    model = load_example("puma560")  # base z up, joint 1 about z: τ1 = z·(r × m g (−z)) = 0
    q = np.random.default_rng(5).uniform(
        model.joint_limits_deg()[:, 0], model.joint_limits_deg()[:, 1], (40, 6)
    )
    # The TCP is (20, 10, 120) mm from the flange in the tool frame: (−20, −10, 0) is on axis 6.
    on_axis = check_loads(10.0, 40, (-model.tool.x, -model.tool.y, 0.0))
    ep = compliance_error_propagation(model, q, np.zeros(6), on_axis, "position")
    result = identify(ep.E, ep.parameters)
    dependent = {d.name: d for d in result.dependent}
    assert "j1.compliance" in dependent and "j6.compliance" in dependent
    assert dependent["j1.compliance"].combination == ()  # no effect on any measurement
    assert dependent["j6.compliance"].combination == ()
    assert {f"j{i}.compliance" for i in range(2, 6)} <= set(result.identifiable)
    # Off the axis (payload at the TCP), the wrist joint carries torque and becomes identifiable.
    at_tcp = check_loads(10.0, 40)
    ep2 = compliance_error_propagation(model, q, np.zeros(6), at_tcp, "position")
    result2 = identify(ep2.E, ep2.parameters)
    assert "j6.compliance" in result2.identifiable
    assert "j1.compliance" in result2.unidentifiable


def test_bad_payloads_are_input_errors_naming_the_field():
    with pytest.raises(MeasurementError) as err:
        check_loads([1.0, -2.0], 2)
    assert err.value.field == "payload_kg[1]"
    with pytest.raises(MeasurementError) as err:
        check_loads([1.0, float("nan")], 2)
    assert err.value.field == "payload_kg[1]"
    with pytest.raises(MeasurementError) as err:
        check_loads([1.0, 2.0, 3.0], 2)
    assert err.value.field == "payload_kg"
    with pytest.raises(MeasurementError) as err:
        check_loads(1.0, 2, [[0, 0, 0], [0, float("inf"), 0]])
    assert err.value.field == "payload_com_mm[1][1]"
    with pytest.raises(ModelError) as err:
        check_loads(1.0, 2, gravity=(0, 0, 0))
    assert err.value.field == "gravity"
    with pytest.raises(MeasurementError) as err:
        Payload(mass_kg=-1)
    assert err.value.field == "payload_kg"
    with pytest.raises(ModelError) as err:
        check_compliance(load_example("seed"), [0, 0, float("nan"), 0, 0, 0])
    assert err.value.field == "j3.compliance"
    with pytest.raises(InputError):
        check_compliance(load_example("seed"), [0, 0])


def test_payloads_become_loads_and_gravity_is_normalized():
    loads = loads_from_payloads(
        [Payload(2.0, (0, 0, 50), (0, 0, -2)), Payload(0.0, gravity=(0, 0, -1))]
    )
    np.testing.assert_array_equal(loads.mass_kg, [2.0, 0.0])
    np.testing.assert_array_equal(loads.com_mm[0], [0, 0, 50])
    np.testing.assert_array_equal(loads.gravity, [0, 0, -1])
    assert loads.subset([1]).n_poses == 1
    with pytest.raises(ModelError):
        loads_from_payloads([Payload(1.0), Payload(1.0, gravity=(1, 0, 0))])
