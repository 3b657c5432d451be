"""Measurement files: CSV in and out, as calibration engineers export them from jigs and trackers.

Format
------
* UTF-8 text (a byte-order mark is ignored); lines starting with ``#`` and blank lines are
  skipped; fields separated by ``,`` (or ``;`` when the header has no comma).
* The first other line is the header. Columns, by name (case and surrounding spaces ignored,
  any order):

  ``q1 … qn``
      joint readings in degrees, one column per joint, numbered from 1 without gaps;
  ``measure``
      the kind: ``pose``, ``position``, ``x``, ``y`` or ``z`` (CONVENTIONS.md);
  ``value1 … valueK`` (K ≤ 6)
      the measured value in mm and degrees: ``x``/``y``/``z`` fill ``value1`` (the one
      coordinate), ``position`` fills ``value1..3`` (x, y, z), ``pose`` fills ``value1..6``
      (x, y, z, rx, ry, rz in the frame convention). Cells a kind does not use stay empty.

  Example::

      q1,q2,q3,q4,q5,q6,measure,value1,value2,value3,value4,value5,value6
      10,-20,30,0,45,0,x,512.25,,,,,
      0,0,0,0,0,0,position,730.1,20.0,315.2,,,

* Errors raise :class:`MeasurementFileError` naming the line (1-based, counting every line of
  the file) and the column, e.g. ``line 7, column 'value2': expected a number, got 'abc'``.

Writing produces this format with all six value columns and numbers in shortest round-trip
form (``repr``), so reading a written file gives back the same measurements exactly.
"""

from __future__ import annotations

import csv
import io
import math
import os
import re

import numpy as np

from core.measurement_set import VALUE_COUNT, MeasurementError, MeasurementSet
from core.measurements import KINDS

_Q = re.compile(r"^q(\d+)$")
_VALUE = re.compile(r"^value(\d+)$")


class MeasurementFileError(MeasurementError):
    """A measurement file is malformed; ``line`` (1-based) and ``column`` say where."""

    def __init__(self, message: str, line: int | None = None, column: str | None = None) -> None:
        where = []
        if line is not None:
            where.append(f"line {line}")
        if column is not None:
            where.append(f"column {column!r}")
        # The field of a request is the file as a whole; line and column are data of their own.
        super().__init__(f"{', '.join(where)}: {message}" if where else message)
        self.detail = message
        self.line = line
        self.column = column

    def __reduce__(self) -> tuple[type, tuple[str, int | None, str | None]]:  # type: ignore[override]
        return (type(self), (self.detail, self.line, self.column))


def _header(cells: list[str], line: int) -> tuple[list[int], int, list[int]]:
    """Column indices of q1..qn, measure, value1..valueK."""
    names = [c.strip().lower() for c in cells]
    q_cols: dict[int, int] = {}
    v_cols: dict[int, int] = {}
    measure = None
    for col, name in enumerate(names):
        shown = cells[col].strip()
        if (m := _Q.match(name)) is not None:
            slot, target = int(m.group(1)), q_cols
        elif (m := _VALUE.match(name)) is not None:
            slot, target = int(m.group(1)), v_cols
        elif name == "measure":
            if measure is not None:
                raise MeasurementFileError("the column appears twice", line, shown)
            measure = col
            continue
        else:
            raise MeasurementFileError(
                "unknown column; expected q1..qn, measure, value1..value6", line, shown
            )
        if slot in target:
            raise MeasurementFileError("the column appears twice", line, shown)
        target[slot] = col
    if not q_cols:
        raise MeasurementFileError("the header has no joint columns q1..qn", line)
    if sorted(q_cols) != list(range(1, len(q_cols) + 1)):
        missing = sorted(set(range(1, max(q_cols) + 1)) - set(q_cols))
        raise MeasurementFileError(f"joint column(s) {[f'q{i}' for i in missing]} missing", line)
    if measure is None:
        raise MeasurementFileError("the header has no 'measure' column", line)
    if not v_cols:
        raise MeasurementFileError("the header has no value columns value1..value6", line)
    if max(v_cols) > 6:
        raise MeasurementFileError(
            "at most six value columns", line, cells[v_cols[max(v_cols)]].strip()
        )
    if sorted(v_cols) != list(range(1, len(v_cols) + 1)):
        missing = sorted(set(range(1, max(v_cols) + 1)) - set(v_cols))
        raise MeasurementFileError(
            f"value column(s) {[f'value{i}' for i in missing]} missing", line
        )
    return (
        [q_cols[i] for i in sorted(q_cols)],
        measure,
        [v_cols[i] for i in sorted(v_cols)],
    )


def _number(text: str, line: int, column: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise MeasurementFileError(f"expected a number, got {text!r}", line, column) from None
    if not math.isfinite(value):
        raise MeasurementFileError(f"expected a finite number, got {text!r}", line, column)
    return value


def _naive_column(text: str, delimiter: str, at: int) -> int:
    """1-based column of character position ``at`` of a line split at every delimiter."""
    return text[:at].count(delimiter) + 1


def _cells(text: str, line: int, delimiter: str, names: list[str] | None = None) -> list[str]:
    """The cells of one line. A record is one line: a quoted field that spans lines (or is not
    closed) and a field over the csv module's limit (128 KiB) are refused naming the line and
    the column (``csv.Error`` is not a ValueError: left alone it would be a defect)."""

    def name(column: int) -> str:
        return names[column - 1] if names and column <= len(names) else f"#{column}"

    try:
        return next(csv.reader([text], delimiter=delimiter, strict=True), [])
    except csv.Error as exc:
        if "field limit" in str(exc):
            fields = text.split(delimiter)
            widest = max(range(len(fields)), key=lambda i: len(fields[i]))
            raise MeasurementFileError(
                f"a cell longer than {csv.field_size_limit()} characters", line, name(widest + 1)
            ) from None
        column = _naive_column(text, delimiter, max(text.find('"'), 0))
        raise MeasurementFileError(
            "a quoted cell is not closed on its line (cells cannot hold line breaks)",
            line,
            name(column),
        ) from None


def parse_measurements_csv(text: str) -> MeasurementSet:
    """Measurements from CSV text (module docstring for the format).

    Returns
    -------
    MeasurementSet (joint readings (N, n) degrees; values (N, 6) NaN-padded, mm / degrees).

    Raises
    ------
    MeasurementFileError naming the line and the column.
    """
    if text.startswith("\ufeff"):
        text = text[1:]
    lines = text.splitlines()
    numbered = [
        (i + 1, ln) for i, ln in enumerate(lines) if ln.strip() and not ln.lstrip().startswith("#")
    ]
    if not numbered:
        raise MeasurementFileError("the file has no header line (q1..qn,measure,value1..)")
    header_line, header_text = numbered[0]
    delimiter = ";" if ("," not in header_text and ";" in header_text) else ","
    header = _cells(header_text, header_line, delimiter)
    labels = [h.strip() for h in header]
    rows = [header] + [_cells(ln, line, delimiter, labels) for line, ln in numbered[1:]]
    q_cols, m_col, v_cols = _header(header, header_line)
    names = [h.strip() for h in header]
    if len(numbered) == 1:
        raise MeasurementFileError("the file has a header but no measurements", header_line)
    n_meas = len(numbered) - 1
    q = np.empty((n_meas, len(q_cols)))
    values = np.full((n_meas, 6), np.nan)
    kinds = []
    for r, ((line, _), cells) in enumerate(zip(numbered[1:], rows[1:], strict=True)):
        if len(cells) > len(header) and any(c.strip() for c in cells[len(header) :]):
            raise MeasurementFileError(
                f"{len(cells)} fields, but the header has {len(header)} columns", line
            )
        cells = [c.strip() for c in cells] + [""] * (len(header) - len(cells))
        for j, col in enumerate(q_cols):
            if cells[col] == "":
                raise MeasurementFileError("missing joint reading", line, names[col])
            q[r, j] = _number(cells[col], line, names[col])
        kind = cells[m_col].lower()
        if kind not in VALUE_COUNT:
            raise MeasurementFileError(
                f"unknown measurement kind {cells[m_col]!r}; expected one of {list(KINDS)}",
                line,
                names[m_col],
            )
        need = VALUE_COUNT[kind]
        if need > len(v_cols):
            raise MeasurementFileError(
                f"{kind!r} needs {need} value columns, the header has {len(v_cols)}",
                line,
                names[m_col],
            )
        for j, col in enumerate(v_cols):
            cell = cells[col]
            if j < need:
                if cell == "":
                    raise MeasurementFileError(
                        f"missing value: {kind!r} takes {need} value(s)", line, names[col]
                    )
                values[r, j] = _number(cell, line, names[col])
            elif cell != "":
                raise MeasurementFileError(
                    f"{kind!r} takes {need} value(s); this cell must be empty, got {cell!r}",
                    line,
                    names[col],
                )
        kinds.append(kind)
    return MeasurementSet(q, np.array(kinds), values)


def format_measurements_csv(measurements: MeasurementSet) -> str:
    """CSV text of ``measurements`` (header ``q1..qn,measure,value1..value6``), exact round trip."""
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    n = measurements.n_joints
    writer.writerow(
        [f"q{i}" for i in range(1, n + 1)] + ["measure"] + [f"value{i}" for i in range(1, 7)]
    )
    for i in range(measurements.n_measurements):
        vals = measurements.value_list(i)
        writer.writerow(
            [repr(float(v)) for v in measurements.q_deg[i]]
            + [str(measurements.kinds[i])]
            + [repr(v) for v in vals]
            + [""] * (6 - len(vals))
        )
    return out.getvalue()


def read_measurements_csv(path: str | os.PathLike[str]) -> MeasurementSet:
    """Read a measurement CSV file (:func:`parse_measurements_csv`)."""
    with open(path, encoding="utf-8", newline="") as fh:
        return parse_measurements_csv(fh.read())


def write_measurements_csv(measurements: MeasurementSet, path: str | os.PathLike[str]) -> None:
    """Write ``measurements`` as a CSV file (:func:`format_measurements_csv`)."""
    with open(path, "w", encoding="utf-8", newline="") as fh:
        fh.write(format_measurements_csv(measurements))
