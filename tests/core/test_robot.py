import math

import numpy as np
import pytest

from core.robot import Frame, Joint, ModelError, RobotModel, example_names, load_example


def test_examples_load_as_data_in_both_variants():
    assert {"seed", "puma560", "ur10"} <= set(example_names())
    nominal, real = load_example("seed"), load_example("seed", "real")
    assert nominal.convention == real.convention == "dh_hayati"
    # Table 1: joint 2 nominal theta -90, real theta -90 + 1.343; tool real (-35.52, 11.1, ...)
    assert nominal.joints[1].theta == -90 and real.joints[1].theta == pytest.approx(-88.657)
    assert real.joints[1].a == 352.778 and real.tool.y == 11.1
    assert load_example("puma560").convention == "mdh"


def test_dict_round_trip():
    model = load_example("puma560", "real")
    assert RobotModel.from_dict(model.to_dict()) == model


def test_parameter_vector_round_trip_in_internal_units():
    model = load_example("seed", "real")
    names = model.parameter_names()
    values = model.parameter_vector(names)
    assert values[names.index("j2.theta")] == pytest.approx(math.radians(-88.657))
    assert values[names.index("j2.a")] == 352.778
    again = model.with_parameters(names, values)
    np.testing.assert_allclose(again.parameter_vector(names), values, rtol=0, atol=1e-12)


def test_parameter_names_by_convention():
    seed = load_example("seed")
    assert len(seed.parameter_names()) == 6 + 6 * 5 + 6
    puma = load_example("puma560")
    assert "j1.beta" not in puma.parameter_names() and len(puma.parameter_names()) == 36


@pytest.mark.parametrize(
    "build, field",
    [
        (lambda: RobotModel("r", "craig", (Joint(),)), "convention"),
        (lambda: RobotModel("r", "mdh", (Joint(beta=1.0),)), "beta"),
        (lambda: RobotModel("r", "mdh", ()), "joints"),
        (lambda: Joint(d=float("nan")), "d"),
        (lambda: Frame(x=float("inf")), "x"),
        (lambda: Joint(min=10, max=-10), "min"),
        (lambda: RobotModel.from_dict({"convention": "mdh", "joints": [{"thet": 0}]}), "thet"),
    ],
)
def test_invalid_models_name_the_field(build, field):
    with pytest.raises(ModelError, match=field):
        build()


def test_check_q_names_joint_count_and_nonfinite_entries():
    model = load_example("seed")
    with pytest.raises(ModelError, match="6 joint values"):
        model.check_q(np.zeros((3, 5)))
    q = np.zeros((3, 6))
    q[2, 4] = np.nan
    with pytest.raises(ModelError, match=r"q\[2\]\[4\]"):
        model.check_q(q)


def test_unknown_and_repeated_parameter_names_rejected():
    model = load_example("seed")
    with pytest.raises(ModelError, match="j7.theta"):
        model.check_parameter_names(["j1.theta", "j7.theta"])
    with pytest.raises(ModelError, match="more than once"):
        model.check_parameter_names(["j1.theta", "j1.theta"])
