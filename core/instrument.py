"""Measuring instruments: what each can see, as small frozen specs validated at construction.

* :class:`Tracker` — a laser tracker and a spherically mounted retroreflector (SMR) on the tool.
  A pose is measurable when the reflector is within the tracker's range, its opening axis points
  at the tracker within the acceptance half-angle (a standard SMR accepts about ±30°), and the
  beam from the reflector to the tracker is not blocked (checked in :mod:`core.feasibility`).
* :class:`Jig` — a fixed probe or calibration jig: a measuring box (base frame) in which the
  probe point on the tool is measured, and the coordinate(s) it measures there (``"x"``, …).

Lengths in mm, angles in degrees (CONVENTIONS.md); every malformed field raises
:class:`InstrumentError` naming it (``instrument.range_mm``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from core.errors import InputError
from core.vocabulary import MEASURES

#: Acceptance half-angle of a standard 1.5" SMR (degrees).
SMR_HALF_ANGLE_DEG = 30.0
#: An axis shorter than this is "zero" (cannot be normalized).
_MIN_AXIS_NORM = 1e-9


class InstrumentError(InputError):
    """An instrument spec is malformed (range, axis, angle, box, measured coordinates)."""


def _numbers(value: object, field: str, size: int) -> tuple[float, ...]:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise InstrumentError(f"expected {size} numbers", field) from None
    if arr.shape != (size,):
        raise InstrumentError(f"expected {size} numbers, got shape {arr.shape}", field)
    if not np.all(np.isfinite(arr)):
        raise InstrumentError(f"expected finite numbers, got {arr.tolist()}", field)
    return tuple(float(v) for v in arr)


@dataclass(frozen=True)
class Tracker:
    """A laser tracker in the robot's base frame and its reflector on the tool.

    position_mm : tracker head (beam origin), base frame, mm.
    range_mm : (min, max) measuring distance, mm, 0 ≤ min < max.
    reflector_mm : reflector centre in the tool frame, mm.
    reflector_axis : reflector opening axis in the tool frame (any non-zero length).
    half_angle_deg : acceptance half-angle about that axis, 0 < angle < 90 degrees.
    field : request path prefix for error messages.
    """

    position_mm: tuple[float, float, float]
    range_mm: tuple[float, float] = (0.0, 40_000.0)
    reflector_mm: tuple[float, float, float] = (0.0, 0.0, 0.0)
    reflector_axis: tuple[float, float, float] = (0.0, 0.0, 1.0)
    half_angle_deg: float = SMR_HALF_ANGLE_DEG
    field: str = "instrument"

    def __post_init__(self) -> None:
        f = self.field
        object.__setattr__(self, "position_mm", _numbers(self.position_mm, f"{f}.position_mm", 3))
        lo, hi = _numbers(self.range_mm, f"{f}.range_mm", 2)
        if lo < 0:
            raise InstrumentError(f"range min must be ≥ 0 mm, got {lo}", f"{f}.range_mm")
        if lo >= hi:
            raise InstrumentError(
                f"range min ({lo} mm) must be less than max ({hi} mm)", f"{f}.range_mm"
            )
        object.__setattr__(self, "range_mm", (lo, hi))
        object.__setattr__(
            self, "reflector_mm", _numbers(self.reflector_mm, f"{f}.reflector_mm", 3)
        )
        axis = np.array(_numbers(self.reflector_axis, f"{f}.reflector_axis", 3))
        norm = float(np.linalg.norm(axis))
        if norm < _MIN_AXIS_NORM:
            raise InstrumentError("the opening axis must not be zero", f"{f}.reflector_axis")
        object.__setattr__(self, "reflector_axis", tuple(float(v) for v in axis / norm))
        angle = _numbers([self.half_angle_deg], f"{f}.half_angle_deg", 1)[0]
        if not 0.0 < angle < 90.0:
            raise InstrumentError(
                f"expected an angle between 0 and 90 degrees (exclusive), got {angle}",
                f"{f}.half_angle_deg",
            )
        object.__setattr__(self, "half_angle_deg", angle)

    @property
    def cos_half_angle(self) -> float:
        """cos of the acceptance half-angle (facing test ``axis · beam ≥ cos``)."""
        return math.cos(math.radians(self.half_angle_deg))


@dataclass(frozen=True)
class Jig:
    """A fixed probe / calibration jig: the probe point is measured inside a box.

    box_min_mm, box_max_mm : the measuring volume's corners, base frame, mm.
    measures : the coordinate(s) it measures there, kinds from CONVENTIONS.md (``"x"``, …).
    probe_mm : the probed point in the tool frame, mm (the TCP by default).
    field : request path prefix for error messages.
    """

    box_min_mm: tuple[float, float, float]
    box_max_mm: tuple[float, float, float]
    measures: tuple[str, ...] = ("x", "y", "z")
    probe_mm: tuple[float, float, float] = (0.0, 0.0, 0.0)
    field: str = "instrument"

    def __post_init__(self) -> None:
        f = self.field
        lo = _numbers(self.box_min_mm, f"{f}.box.min", 3)
        hi = _numbers(self.box_max_mm, f"{f}.box.max", 3)
        for k in range(3):
            if lo[k] >= hi[k]:
                raise InstrumentError(
                    f"{'xyz'[k]} must be larger than min's ({hi[k]} <= {lo[k]} mm)",
                    f"{f}.box.max",
                )
        object.__setattr__(self, "box_min_mm", lo)
        object.__setattr__(self, "box_max_mm", hi)
        measures = (self.measures,) if isinstance(self.measures, str) else tuple(self.measures)
        if not measures:
            raise InstrumentError("expected at least one measured kind", f"{f}.measures")
        for i, kind in enumerate(measures):
            if kind not in MEASURES:
                raise InstrumentError(
                    f"unknown measurement kind {kind!r}; expected one of {list(MEASURES)}",
                    f"{f}.measures[{i}]",
                )
        object.__setattr__(self, "measures", measures)
        object.__setattr__(self, "probe_mm", _numbers(self.probe_mm, f"{f}.probe_mm", 3))


Instrument = Tracker | Jig


def check_kinds_measurable(
    kinds: Sequence[str] | np.ndarray, instrument: Instrument | None
) -> None:
    """Refuse measurement kinds the instrument does not measure (field ``measure``)."""
    if not isinstance(instrument, Jig):
        return
    bad = sorted({str(k) for k in kinds} - set(instrument.measures))
    if bad:
        raise InstrumentError(f"the jig measures {list(instrument.measures)}, not {bad}", "measure")
