"""Instrument specs: validated at construction, errors naming the field."""

from __future__ import annotations

import pytest

from core.instrument import InstrumentError, Jig, Tracker, check_kinds_measurable


def test_tracker_normalizes_the_axis() -> None:
    t = Tracker(position_mm=(1, 2, 3), reflector_axis=(0, 0, 5))
    assert t.reflector_axis == (0.0, 0.0, 1.0)
    assert t.cos_half_angle == pytest.approx(3**0.5 / 2)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"range_mm": (5000, 1000)}, "instrument.range_mm"),
        ({"range_mm": (-1, 1000)}, "instrument.range_mm"),
        ({"reflector_axis": (0, 0, 0)}, "instrument.reflector_axis"),
        ({"half_angle_deg": 0}, "instrument.half_angle_deg"),
        ({"half_angle_deg": 90}, "instrument.half_angle_deg"),
        ({"half_angle_deg": -5}, "instrument.half_angle_deg"),
        ({"position_mm": (0, 0)}, "instrument.position_mm"),
        ({"reflector_mm": (0, 0, float("inf"))}, "instrument.reflector_mm"),
    ],
)
def test_bad_tracker_specs_name_the_field(kwargs, field) -> None:
    spec = {"position_mm": (2000, 0, 0)} | kwargs
    with pytest.raises(InstrumentError) as err:
        Tracker(**spec)
    assert err.value.field == field


def test_jig() -> None:
    jig = Jig(box_min_mm=(0, 0, 0), box_max_mm=(1, 1, 1), measures="z")
    assert jig.measures == ("z",)
    check_kinds_measurable(["z", "z"], jig)
    with pytest.raises(InstrumentError) as err:
        check_kinds_measurable(["x"], jig)
    assert err.value.field == "measure"
    with pytest.raises(InstrumentError) as err:
        Jig(box_min_mm=(0, 0, 0), box_max_mm=(1, 0, 1))
    assert err.value.field == "instrument.box.max"
    with pytest.raises(InstrumentError) as err:
        Jig(box_min_mm=(0, 0, 0), box_max_mm=(1, 1, 1), measures=("x", "w"))
    assert err.value.field == "instrument.measures[1]"
