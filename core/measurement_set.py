"""Measured TCP data at known joint readings: the input of calibration (CONVENTIONS.md).

A measurement is one pose: joint readings ``q`` (degrees), a kind (``pose``, ``position``,
``x``, ``y``, ``z``) and its value in interface units. Values are stored as an (N, 6) array
padded with NaN so that mixed kinds fit one array:

========== ================================================================
kind       columns of ``values``
========== ================================================================
x, y, z    column 0: the one measured TCP coordinate (mm, base frame)
position   columns 0–2: x, y, z (mm)
pose       columns 0–5: x, y, z (mm), rx, ry, rz (degrees, frame convention
           ``Trans · Rz(rz) · Ry(ry) · Rx(rx)``)
========== ================================================================
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, cast

import numpy as np

from core.errors import MeasurementError
from core.measurements import KIND_ROWS, KINDS

#: Number of value columns each kind uses.
VALUE_COUNT: dict[str, int] = {"pose": 6, "position": 3, "x": 1, "y": 1, "z": 1}


def _number(value: Any, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise MeasurementError(f"expected a number, got {value!r}", field=where)
    out = float(value)
    if not math.isfinite(out):
        raise MeasurementError(f"expected a finite number, got {out}", field=where)
    return out


@dataclass(frozen=True)
class MeasurementSet:
    """N measurements.

    Attributes
    ----------
    q_deg : array, shape (N, n), joint readings in degrees.
    kinds : array, shape (N,), each ``"pose" | "position" | "x" | "y" | "z"`` (a single string
        is given to every measurement).
    values : array, shape (N, 6), interface units, NaN in the columns a kind does not use
        (module docstring).
    """

    q_deg: np.ndarray
    kinds: np.ndarray
    values: np.ndarray

    def __post_init__(self) -> None:
        try:
            q = np.array(self.q_deg, dtype=float)
        except (TypeError, ValueError):
            raise MeasurementError(
                "expected numbers, shape (N, n)", field="measurements.q"
            ) from None
        if q.ndim != 2 or q.shape[0] == 0 or q.shape[1] == 0:
            raise MeasurementError(
                f"expected shape (N, n) with N, n ≥ 1, got {q.shape}", field="measurements.q"
            )
        n_meas = q.shape[0]
        bad = np.argwhere(~np.isfinite(q))
        if bad.size:
            i, j = (int(v) for v in bad[0])
            raise MeasurementError(
                f"expected a finite angle, got {q[i, j]}", field=f"measurements[{i}].q[{j}]"
            )
        if isinstance(self.kinds, str):  # one kind for every measurement
            kinds = np.full(n_meas, self.kinds)
        else:
            kinds = np.array([str(k) for k in np.asarray(self.kinds, dtype=object).ravel()])
        if kinds.shape != (n_meas,):
            raise MeasurementError(
                f"expected {n_meas} kinds (one per measurement), got {kinds.shape[0]}",
                field="measurements.measure",
            )
        for i, k in enumerate(kinds):
            if k not in KIND_ROWS:
                raise MeasurementError(
                    f"unknown kind {k!r}; expected one of {list(KINDS)}",
                    field=f"measurements[{i}].measure",
                )
        kinds = kinds.astype("<U8")
        try:
            values = np.array(self.values, dtype=float)
        except (TypeError, ValueError):
            raise MeasurementError(
                "expected numbers, shape (N, 6)", field="measurements.value"
            ) from None
        if values.shape != (n_meas, 6):
            raise MeasurementError(
                f"expected shape ({n_meas}, 6) (NaN-padded), got {values.shape}",
                field="measurements.value",
            )
        used = np.arange(6)[None, :] < value_counts(kinds)[:, None]
        bad = np.argwhere(used & ~np.isfinite(values))
        if bad.size:
            i, j = (int(v) for v in bad[0])
            raise MeasurementError(
                f"expected a finite number for {kinds[i]!r}, got {values[i, j]}",
                field=f"measurements[{i}].value[{j}]",
            )
        values[~used] = np.nan
        for arr in (q, kinds, values):
            arr.setflags(write=False)
        object.__setattr__(self, "q_deg", q)
        object.__setattr__(self, "kinds", kinds)
        object.__setattr__(self, "values", values)

    @property
    def n_measurements(self) -> int:
        """Number of measurements N."""
        return int(self.q_deg.shape[0])

    def __len__(self) -> int:
        return self.n_measurements

    @property
    def n_joints(self) -> int:
        """Joint readings per measurement n."""
        return int(self.q_deg.shape[1])

    def value_list(self, index: int) -> list[float]:
        """The value of measurement ``index`` as its kind's numbers (1, 3 or 6)."""
        return [float(v) for v in self.values[index, : VALUE_COUNT[str(self.kinds[index])]]]

    def subset(self, indices: Sequence[int] | np.ndarray) -> MeasurementSet:
        """The measurements at ``indices`` (or a boolean mask), in that order."""
        idx = np.asarray(indices)
        return MeasurementSet(self.q_deg[idx], self.kinds[idx], self.values[idx])

    @classmethod
    def from_lists(
        cls,
        q: Sequence[Sequence[float]],
        kinds: Sequence[str] | str,
        values: Sequence[float | Sequence[float]],
        where: str = "measurements",
    ) -> MeasurementSet:
        """Build from plain lists, as the HTTP layer receives them.

        Parameters
        ----------
        q : N lists of n joint readings (degrees).
        kinds : one kind per measurement, or one kind for all.
        values : per measurement a number (``x``/``y``/``z``) or a list of 1, 3 or 6 numbers as
            the kind needs (mm; pose rx, ry, rz in degrees).
        where : prefix of the field names in error messages.

        Raises
        ------
        MeasurementError naming the field, e.g.
        ``measurements[3].value: expected 3 numbers for 'position', got 1``.
        """
        q_list = list(q)
        n_meas = len(q_list)
        if n_meas == 0:
            raise MeasurementError("expected at least one measurement", field=where)
        kind_list = [kinds] * n_meas if isinstance(kinds, str) else list(kinds)
        value_list = list(values)
        if len(kind_list) != n_meas or len(value_list) != n_meas:
            raise MeasurementError(
                f"expected as many kinds and values as joint readings ({n_meas}), got "
                f"{len(kind_list)} kinds and {len(value_list)} values",
                field=where,
            )
        n_joints = None
        q_arr = []
        for i, row in enumerate(q_list):
            if isinstance(row, (str, bytes)) or not isinstance(row, Sequence | np.ndarray):
                raise MeasurementError("expected a list of joint angles", field=f"{where}[{i}].q")
            nums = [_number(v, f"{where}[{i}].q[{j}]") for j, v in enumerate(row)]
            if n_joints is None:
                n_joints = len(nums)
                if n_joints == 0:
                    raise MeasurementError(
                        "expected at least one joint angle", field=f"{where}[{i}].q"
                    )
            elif len(nums) != n_joints:
                raise MeasurementError(
                    f"expected {n_joints} joint angles (as in {where}[0].q), got {len(nums)}",
                    field=f"{where}[{i}].q",
                )
            q_arr.append(nums)
        out = np.full((n_meas, 6), np.nan)
        kind_arr = []
        for i, (kind, value) in enumerate(zip(kind_list, value_list, strict=True)):
            if not isinstance(kind, str) or kind not in KIND_ROWS:
                raise MeasurementError(
                    f"unknown kind {kind!r}; expected one of {list(KINDS)}",
                    field=f"{where}[{i}].measure",
                )
            need = VALUE_COUNT[kind]
            if isinstance(value, Sequence | np.ndarray) and not isinstance(value, (str, bytes)):
                nums = list(value)
            else:
                nums = [cast(float, value)]  # checked by _number below
            if len(nums) != need:
                plural = "number" if need == 1 else "numbers"
                raise MeasurementError(
                    f"expected {need} {plural} for {kind!r}, got {len(nums)}",
                    field=f"{where}[{i}].value",
                )
            out[i, :need] = [_number(v, f"{where}[{i}].value[{j}]") for j, v in enumerate(nums)]
            kind_arr.append(kind)
        return cls(np.array(q_arr), np.array(kind_arr), out)


def value_counts(kinds: np.ndarray) -> np.ndarray:
    """Value columns each measurement uses, shape (N,)."""
    return np.array([VALUE_COUNT[str(k)] for k in kinds], dtype=int)
