import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from core.frames import transform_from_frame
from core.kinematics import forward_kinematics, tcp_frames
from core.robot import Joint, RobotModel, load_example
from tests.core.strategies import joint_readings, models


def test_seed_nominal_at_zero_worked_by_hand():
    # A1 = Rx(-90): z1 = +y0, y1 = -z0.   A2 = Rz(-90) Tx(350): x2 = +z0, o2 = (0, 0, 350).
    # A3 = Tz(80) Rx(-90): o3 = (0, 80, 350), z3 = +x0.   A4 = Tz(350) Rx(90): o4 = (350, 80, 350),
    # z4 = +y0.   A5 = Tz(-60) Rx(-90): o5 = (350, 20, 350), x5 = +z0, y5 = -y0, z5 = +x0.
    # Tool Trans(-35, 0, 380) Ry(-32): p = o5 - 35 x5 + 380 z5 = (730, 20, 315); then
    # x = cos32 x5 + sin32 z5, z = cos32 z5 - sin32 x5.
    T = forward_kinematics(load_example("seed"), np.zeros(6))[0]
    c, s = np.cos(np.radians(32)), np.sin(np.radians(32))
    expected = np.array([[s, 0, c, 730], [0, -1, 0, 20], [c, 0, -s, 315], [0, 0, 0, 1]])
    np.testing.assert_allclose(T, expected, atol=1e-12)


def test_seed_nominal_joint1_quarter_turn():
    # Joint 1 turns about the base z axis: (730, 20, 315) → (-20, 730, 315).
    T = forward_kinematics(load_example("seed"), [90, 0, 0, 0, 0, 0])[0]
    np.testing.assert_allclose(T[:3, 3], [-20, 730, 315], atol=1e-9)


def test_puma_mdh_at_zero_is_craigs_textbook_position():
    # Craig's PUMA 560 at q = 0: wrist centre (a2 + a3, d3, -d4) = (452.12, 149.09, -433.07),
    # R = diag(1, -1, -1); the tool adds (20, 10, 120) in that frame.
    T = forward_kinematics(load_example("puma560"), np.zeros(6))[0]
    np.testing.assert_allclose(T[:3, :3], np.diag([1.0, -1.0, -1.0]), atol=1e-12)
    np.testing.assert_allclose(T[:3, 3], [472.12, 139.09, -553.07], atol=1e-9)


def _reference_fk(model, q):
    """Product of 4 × 4 matrices, one pose at a time, written straight from CONVENTIONS.md
    (a URDF joint's motion about / along its axis by Rodrigues' formula)."""

    def rot(axis, deg):
        f = np.zeros(6)
        f[3 + "xyz".index(axis)] = deg
        return transform_from_frame(f)

    def trans(axis, v):
        f = np.zeros(6)
        f["xyz".index(axis)] = v
        return transform_from_frame(f)

    def motion(u, joint, qi):
        out = np.eye(4)
        if joint.prismatic:
            out[:3, 3] = np.asarray(u) * qi
            return out
        k = np.array([[0, -u[2], u[1]], [u[2], 0, -u[0]], [-u[1], u[0], 0]])
        t = np.radians(qi)
        out[:3, :3] = np.eye(3) + np.sin(t) * k + (1 - np.cos(t)) * k @ k
        return out

    out = transform_from_frame(np.array(list(model.base.to_dict().values())))
    for j, qi in zip(model.joints, q, strict=True):
        th, d = (j.theta, j.d + qi) if j.prismatic else (j.theta + qi, j.d)
        if model.convention in ("dh_hayati", "dh"):
            parts = [rot("z", th), trans("z", d), trans("x", j.a), rot("x", j.alpha)]
            parts += [rot("y", j.beta)]
        elif model.convention == "mdh":
            parts = [rot("x", j.alpha), trans("x", j.a), rot("z", th), trans("z", d)]
        else:
            origin = transform_from_frame(np.array([j.x, j.y, j.z, j.rx, j.ry, j.rz]))
            parts = [origin, motion(j.axis, j, qi)]
        for p in parts:
            out = out @ p
    return out @ transform_from_frame(np.array(list(model.tool.to_dict().values())))


@given(models(), st.integers(0, 2**31))
def test_vectorized_fk_equals_matrix_product(model, seed):
    q = joint_readings(model, 5, seed)
    T = forward_kinematics(model, q)
    for i in range(5):
        np.testing.assert_allclose(T[i], _reference_fk(model, q[i]), atol=1e-9)


def test_tcp_frames_reproduce_transforms():
    model = load_example("seed", "real")
    q = np.random.default_rng(3).uniform(-90, 90, (20, 6))
    np.testing.assert_allclose(
        transform_from_frame(tcp_frames(model, q)), forward_kinematics(model, q), atol=1e-9
    )


@given(models(conventions=("dh",)), st.integers(0, 2**31))
def test_standard_dh_is_hayati_with_zero_beta(model, seed):
    q = joint_readings(model, 4, seed)
    hayati = RobotModel.from_dict({**model.to_dict(), "convention": "dh_hayati"})
    np.testing.assert_allclose(forward_kinematics(model, q), forward_kinematics(hayati, q))
    assert "j1.beta" not in model.parameter_names()


def test_prismatic_reading_adds_to_d_in_mm():
    joint = Joint(theta=30, d=100, a=50, alpha=-90, type="prismatic", min=0, max=500)
    for convention in ("dh", "dh_hayati", "mdh"):
        moving = RobotModel("p", convention, (joint,))
        fixed = RobotModel("p", convention, (Joint(theta=30, d=100 + 123.0, a=50, alpha=-90),))
        np.testing.assert_allclose(
            forward_kinematics(moving, [[123.0]]), forward_kinematics(fixed, [[0.0]]), atol=1e-12
        )
