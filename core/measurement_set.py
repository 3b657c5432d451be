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
    payload_kg : array, shape (N,), the payload carried at each measurement (kg, ≥ 0; None or
        omitted: 0), for joint compliance (core.compliance).
    payload_com_mm : array, shape (N, 3), its centre of mass in the tool frame (mm; None: the
        TCP).
    """

    q_deg: np.ndarray
    kinds: np.ndarray
    values: np.ndarray
    payload_kg: np.ndarray | None = None
    payload_com_mm: np.ndarray | None = None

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
        payload, com = _payloads(self.payload_kg, self.payload_com_mm, n_meas)
        for arr in (q, kinds, values, payload, com):
            arr.setflags(write=False)
        object.__setattr__(self, "q_deg", q)
        object.__setattr__(self, "kinds", kinds)
        object.__setattr__(self, "values", values)
        object.__setattr__(self, "payload_kg", payload)
        object.__setattr__(self, "payload_com_mm", com)

    @property
    def has_payload(self) -> bool:
        """True when some measurement carries a payload."""
        return bool(np.any(cast(np.ndarray, self.payload_kg) > 0))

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
        return MeasurementSet(
            self.q_deg[idx],
            self.kinds[idx],
            self.values[idx],
            cast(np.ndarray, self.payload_kg)[idx],
            cast(np.ndarray, self.payload_com_mm)[idx],
        )

    @classmethod
    def from_lists(
        cls,
        q: Sequence[Sequence[float]],
        kinds: Sequence[str] | str,
        values: Sequence[float | Sequence[float]],
        where: str = "measurements",
        payload_kg: Sequence[float | None] | None = None,
        payload_com_mm: Sequence[Sequence[float] | None] | None = None,
    ) -> MeasurementSet:
        """Build from plain lists, as the HTTP layer receives them.

        Parameters
        ----------
        q : N lists of n joint readings (degrees).
        kinds : one kind per measurement, or one kind for all.
        values : per measurement a number (``x``/``y``/``z``) or a list of 1, 3 or 6 numbers as
            the kind needs (mm; pose rx, ry, rz in degrees).
        where : prefix of the field names in error messages.
        payload_kg : per measurement its payload (kg) or None (0); None: no payloads.
        payload_com_mm : per measurement its payload's centre of mass (x, y, z mm in the tool
            frame) or None (the TCP).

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
        payload = np.zeros(n_meas)
        com = np.zeros((n_meas, 3))
        for name, given in (("payload_kg", payload_kg), ("payload_com_mm", payload_com_mm)):
            if given is not None and len(given) != n_meas:
                raise MeasurementError(
                    f"expected one {name} per measurement ({n_meas}), got {len(given)}",
                    field=f"{where}.{name}",
                )
        for i, mass in enumerate(payload_kg or ()):
            if mass is not None:
                payload[i] = _mass(mass, f"{where}[{i}].payload_kg")
        for i, point in enumerate(payload_com_mm or ()):
            if point is None:
                continue
            if isinstance(point, (str, bytes)) or not isinstance(point, Sequence | np.ndarray):
                raise MeasurementError(
                    "expected x, y, z in mm", field=f"{where}[{i}].payload_com_mm"
                )
            if len(point) != 3:
                raise MeasurementError(
                    f"expected 3 numbers (x, y, z mm), got {len(point)}",
                    field=f"{where}[{i}].payload_com_mm",
                )
            com[i] = [_number(v, f"{where}[{i}].payload_com_mm[{j}]") for j, v in enumerate(point)]
        return cls(np.array(q_arr), np.array(kind_arr), out, payload, com)


def _mass(value: Any, where: str) -> float:
    """A payload mass: a finite number ≥ 0 (kg)."""
    out = _number(value, where)
    if out < 0:
        raise MeasurementError(f"expected a mass ≥ 0 kg, got {out}", field=where)
    return out


def _payloads(payload_kg: Any, payload_com_mm: Any, n_meas: int) -> tuple[np.ndarray, np.ndarray]:
    """Payload masses (N,) and centres of mass (N, 3), zeros when not given; checked."""
    if payload_kg is None:
        payload = np.zeros(n_meas)
    else:
        try:
            payload = np.array(payload_kg, dtype=float)
        except (TypeError, ValueError):
            raise MeasurementError(
                "expected numbers (kg)", field="measurements.payload_kg"
            ) from None
        if payload.ndim == 0:
            payload = np.full(n_meas, float(payload))
        if payload.shape != (n_meas,):
            raise MeasurementError(
                f"expected {n_meas} payloads (one per measurement), got shape {payload.shape}",
                field="measurements.payload_kg",
            )
        bad = np.flatnonzero(~np.isfinite(payload) | (payload < 0))
        if bad.size:
            raise MeasurementError(
                f"expected a finite mass ≥ 0 kg, got {payload[bad[0]]}",
                field=f"measurements[{bad[0]}].payload_kg",
            )
    if payload_com_mm is None:
        com = np.zeros((n_meas, 3))
    else:
        try:
            com = np.array(payload_com_mm, dtype=float)
        except (TypeError, ValueError):
            raise MeasurementError(
                "expected numbers, shape (N, 3)", field="measurements.payload_com_mm"
            ) from None
        if com.shape == (3,):
            com = np.tile(com, (n_meas, 1))
        if com.shape != (n_meas, 3):
            raise MeasurementError(
                f"expected shape ({n_meas}, 3), got {com.shape}",
                field="measurements.payload_com_mm",
            )
        where = np.argwhere(~np.isfinite(com))
        if where.size:
            i, j = (int(v) for v in where[0])
            raise MeasurementError(
                f"expected a finite number, got {com[i, j]}",
                field=f"measurements[{i}].payload_com_mm[{j}]",
            )
    return payload, com


def value_counts(kinds: np.ndarray) -> np.ndarray:
    """Value columns each measurement uses, shape (N,)."""
    return np.array([VALUE_COUNT[str(k)] for k in kinds], dtype=int)
