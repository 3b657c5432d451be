import numpy as np
import pytest

from core.identifiability import identify
from core.jacobian import error_propagation
from core.robot import Joint, RobotModel, load_example

SEED = load_example("seed")
Q = np.random.default_rng(11).uniform(-150, 150, (120, 6))
J6 = {f"j6.{k}" for k in ("theta", "d", "a", "alpha", "beta")}
TOOL_ROT = {"tool.rx", "tool.ry", "tool.rz"}


@pytest.mark.parametrize("kinds", ["position", ["x", "y", "z"] * 40])
def test_seed_tool_rotation_and_joint6_are_dependent(kinds):
    ep = error_propagation(SEED, Q, kinds)
    result = identify(ep.E, ep.parameters)
    assert TOOL_ROT | J6 <= set(result.unidentifiable)
    s = np.linalg.svd(ep.E, compute_uv=False)
    assert result.rank == int(np.sum(s > 1e-9 * s[0]))
    assert result.rank == len(result.identifiable)
    for dep in result.dependent:
        if dep.name in TOOL_ROT:
            assert dep.combination == ()  # no effect on positions at all


def test_pose_data_identifies_tool_rotation():
    ep = error_propagation(SEED, Q[:30], "pose")
    result = identify(ep.E, ep.parameters)
    assert not TOOL_ROT & set(result.unidentifiable)


def test_dependency_combination_reproduces_the_column():
    ep = error_propagation(load_example("seed", "real"), Q, "position")
    result = identify(ep.E, ep.parameters)
    col = {n: ep.E[:, i] for i, n in enumerate(ep.parameters)}
    checked = 0
    for dep in result.dependent:
        if dep.combination:
            rebuilt = sum(
                c * col[n] for n, c in zip(dep.combination, dep.coefficients, strict=True)
            )
            np.testing.assert_allclose(
                rebuilt, col[dep.name], atol=1e-6 * np.abs(col[dep.name]).max()
            )
            checked += 1
    assert checked >= 5


def test_identifiable_columns_are_full_rank_and_span_everything():
    ep = error_propagation(SEED, Q, ["x", "y", "z"] * 40)
    result = identify(ep.E, ep.parameters)
    keep = [ep.parameters.index(n) for n in result.identifiable]
    sub = ep.E[:, keep]
    assert np.linalg.matrix_rank(sub) == len(keep)
    # Adding any dependent column does not raise the rank.
    assert np.linalg.matrix_rank(ep.E) == len(keep)


def test_parallel_axes_name_the_pair():
    # Standard DH (beta fixed out): axes 2 and 3 parallel, so j2.d and j3.d move the TCP alike.
    model = RobotModel(
        "planar-ish",
        "dh_hayati",
        (
            Joint(0, 300, 0, 90),
            Joint(0, 0, 400, 0),
            Joint(0, 0, 300, 90),
            Joint(0, 250, 0, -90),
            Joint(0, 0, 0, 90),
            Joint(0, 100, 0, 0),
        ),
    )
    names = [n for n in model.parameter_names() if not n.endswith(".beta")]
    ep = error_propagation(model, Q, "position", names)
    result = identify(ep.E, ep.parameters)
    dep = {d.name: d for d in result.dependent}
    assert "j2.d" in dep and "j3.d" in dep["j2.d"].combination


def test_tolerance_is_reported_and_validated():
    ep = error_propagation(SEED, Q[:10], "position")
    assert identify(ep.E, ep.parameters, rtol=1e-6).rtol == 1e-6
    with pytest.raises(ValueError, match="rtol"):
        identify(ep.E, ep.parameters, rtol=2.0)
    with pytest.raises(ValueError, match="E"):
        identify(ep.E[:, :3], ep.parameters)


@pytest.mark.parametrize("name", ["seed", "puma560", "ur10"])
@pytest.mark.parametrize("kinds", ["position", "xyz", "pose"])
def test_result_depends_on_e_only_through_its_gram_matrix(name, kinds):
    # The kept set must not hinge on rounding noise: E and its square R factor (same EᵀE)
    # give the same answer. (Unpivoted QR in preference order did not: on the L × L factor a
    # rejected column's noise reflector removed real directions from later columns.)
    import scipy.linalg

    model = load_example(name)
    q = np.random.default_rng(5).uniform(-170, 170, (3000, model.n_joints))
    k = ["x", "y", "z"] * 1000 if kinds == "xyz" else kinds
    ep = error_propagation(model, q, k)
    R = scipy.linalg.qr(ep.E, mode="economic")[1]
    tall, square = identify(ep.E, ep.parameters), identify(R, ep.parameters)
    assert tall.rank == square.rank
    assert tall.identifiable == square.identifiable
    assert [d.combination for d in tall.dependent] == [d.combination for d in square.dependent]
