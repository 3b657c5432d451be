"""Measurement kinds, the rows each contributes, and per-row noise (CONVENTIONS.md)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from core.errors import MeasurementError

#: Rows of the 6-row pose error (dx, dy, dz mm; dphi_x, dphi_y, dphi_z rad) each kind measures.
KIND_ROWS: dict[str, tuple[int, ...]] = {
    "pose": (0, 1, 2, 3, 4, 5),
    "position": (0, 1, 2),
    "x": (0,),
    "y": (1,),
    "z": (2,),
}
KINDS = tuple(KIND_ROWS)


@dataclass(frozen=True)
class Noise:
    """Measurement noise, one σ per row type: position rows in mm, orientation rows in degrees."""

    position_mm: float = 1.0
    orientation_deg: float = 1.0

    def __post_init__(self) -> None:
        for name in ("position_mm", "orientation_deg"):
            value = float(getattr(self, name))
            if not math.isfinite(value) or value <= 0:
                raise MeasurementError(
                    f"expected a positive finite number, got {value}", field=f"noise.{name}"
                )
            object.__setattr__(self, name, value)

    def row_sigma(self, components: np.ndarray) -> np.ndarray:
        """σ per row in internal units (mm for components 0–2, rad for 3–5)."""
        return np.where(
            np.asarray(components) < 3, self.position_mm, math.radians(self.orientation_deg)
        )


def check_kinds(
    kinds: str | Sequence[str] | np.ndarray, n_poses: int, where: str = "measure"
) -> np.ndarray:
    """Kinds as a string array, shape (N,); one kind broadcasts to every pose."""
    if isinstance(kinds, str):
        if kinds not in KIND_ROWS:
            raise MeasurementError(
                f"unknown measurement kind {kinds!r}; expected one of {list(KINDS)}", field=where
            )
        return np.full(n_poses, kinds, dtype="<U8")
    arr = np.asarray(list(kinds), dtype=object)
    if arr.shape != (n_poses,):
        raise MeasurementError(
            f"expected {n_poses} measurement kinds, got {arr.shape[0]}", field=where
        )
    bad = np.flatnonzero(~np.isin(arr, KINDS))
    if bad.size:
        raise MeasurementError(
            f"unknown measurement kind {arr[bad[0]]!r}; expected one of {list(KINDS)}",
            field=f"{where}[{bad[0]}]",
        )
    return arr.astype("<U8")


def kind_codes(kinds: np.ndarray) -> np.ndarray:
    """Index of each kind in :data:`KINDS`, shape (N,)."""
    codes = np.full(len(kinds), -1, dtype=int)
    for code, kind in enumerate(KINDS):
        codes[kinds == kind] = code
    return codes


_ROW_COUNT = np.array([len(KIND_ROWS[k]) for k in KINDS], dtype=int)
_ROW_TABLE = np.array([list(KIND_ROWS[k]) + [-1] * (6 - len(KIND_ROWS[k])) for k in KINDS])


def rows_per_pose(kinds: np.ndarray) -> np.ndarray:
    """Rows each pose contributes, shape (N,)."""
    return _ROW_COUNT[kind_codes(kinds)]


def row_layout(kinds: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For kinds (N,): ``(row_pose, row_component)``, each shape (m,), in pose order."""
    codes = kind_codes(kinds)
    counts = _ROW_COUNT[codes]
    row_pose = np.repeat(np.arange(len(kinds)), counts)
    starts = np.cumsum(counts) - counts
    offset = np.arange(int(counts.sum())) - np.repeat(starts, counts)
    return row_pose, _ROW_TABLE[codes[row_pose], offset]
