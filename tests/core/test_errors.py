"""Typed engine errors: every input error is an InputError with its field as data, picklable
(engine worker processes send them back), and the old class names still import."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

import core.errors
from core.compensation import CompensationError, compensate
from core.errors import InputError
from core.estimation import EstimationError, calibrate
from core.identifiability import IdentifiabilityError, identify
from core.measurement_io import MeasurementFileError, parse_measurements_csv
from core.measurement_set import MeasurementError, MeasurementSet
from core.observability import assess_poses
from core.robot import ModelError, RobotModel, load_example


def _subclasses(cls: type) -> list[type]:
    out = []
    for sub in cls.__subclasses__():
        out += [sub, *_subclasses(sub)]
    return out


def test_old_names_are_the_core_errors() -> None:
    assert ModelError is core.errors.ModelError
    assert MeasurementError is core.errors.MeasurementError
    assert EstimationError is core.errors.EstimationError
    assert CompensationError is core.errors.CompensationError
    assert issubclass(IdentifiabilityError, core.errors.IdentifiabilityInputError)
    assert issubclass(MeasurementFileError, MeasurementError)


@pytest.mark.parametrize(
    "cls", [c for c in [InputError, *_subclasses(InputError)] if c.__module__.startswith("core")]
)
def test_every_core_input_error_pickles_with_its_field(cls: type) -> None:
    if cls is IdentifiabilityError:
        ident = identify(np.array([[1.0, 1.0], [2.0, 2.0]]), ["a", "b"])
        err = cls(ident, "parameters")
    elif cls is MeasurementFileError:
        err = cls("expected a number", 3, "q1")
    else:
        err = cls("expected a number", field="joints[2].min")
    back = pickle.loads(pickle.dumps(err))
    assert type(back) is cls
    assert (back.field, back.message, str(back)) == (err.field, err.message, str(err))
    if cls is IdentifiabilityError:
        assert back.result.dependent == err.result.dependent
    if cls is MeasurementFileError:
        assert (back.line, back.column) == (3, "q1")


def test_field_is_data_and_the_text_keeps_the_prefix() -> None:
    data = load_example("seed").to_dict()
    data["joints"][2] = {**data["joints"][2], "min": 5.0, "max": -5.0}
    with pytest.raises(ModelError) as info:
        RobotModel.from_dict(data)
    assert info.value.field == "joints[2].min"
    assert str(info.value).startswith("joints[2].min: ")
    with pytest.raises(MeasurementError) as info:
        MeasurementSet.from_lists([[0.0] * 6], ["position"], [[1.0, 2.0]])
    assert info.value.field == "measurements[0].value"
    assert "expected 3 numbers" in info.value.message


def test_each_module_raises_its_subclass() -> None:
    model = load_example("seed")
    ms = MeasurementSet.from_lists([[0.0] * 6], ["x"], [[1.0]])
    with pytest.raises(EstimationError) as est:
        calibrate(model, ms, robust="magic")
    assert est.value.field == "robust"
    with pytest.raises(CompensationError) as comp:
        compensate(model, targets_frames=[[np.nan, 0.0, 0.0]])
    assert comp.value.field == "targets[0][0]"
    with pytest.raises(MeasurementFileError):
        parse_measurements_csv("q1,q2,measure,value1\n0,x,x,1\n")
    with pytest.raises(IdentifiabilityError) as ident:
        assess_poses(model, np.zeros((1, 6)), ["x"], ["tool.x", "j1.theta", "j6.d"])
    assert ident.value.field == "parameters" and isinstance(ident.value, InputError)
    with pytest.raises(InputError) as q:
        model.check_q([[0.0] * 5])
    assert q.value.field == "q"
