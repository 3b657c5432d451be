"""Measurement files: CSV in and out, as calibration engineers export them from jigs and trackers.

Format
------
* UTF-8 text (a byte-order mark is ignored); lines starting with ``#`` and blank lines are
  skipped; fields separated by ``,`` (or ``;`` when the header has no comma).
* The first other line is the header. Columns, by name (case and surrounding spaces ignored,
  any order):

  ``id`` (optional)
      the measurement's (the pose's) id, unique in the file; default the row index ``0, 1, …``;
  ``q1 … qn``
      joint readings in degrees, one column per joint, numbered from 1 without gaps;
  ``measure``
      the kind: ``pose``, ``position``, ``x``, ``y`` or ``z`` (CONVENTIONS.md);
  ``value1 … valueK`` (K ≤ 6)
      the measured value in mm and degrees: ``x``/``y``/``z`` fill ``value1`` (the one
      coordinate), ``position`` fills ``value1..3`` (x, y, z), ``pose`` fills ``value1..6``
      (x, y, z, rx, ry, rz in the frame convention). Cells a kind does not use stay empty;
  ``payload_kg`` (optional)
      the payload carried at that measurement, kg (≥ 0; an empty cell is 0), for joint
      compliance (core.compliance; its centre of mass is the TCP).

  Example::

      q1,q2,q3,q4,q5,q6,measure,value1,value2,value3,value4,value5,value6
      10,-20,30,0,45,0,x,512.25,,,,,
      0,0,0,0,0,0,position,730.1,20.0,315.2,,,

* Errors raise :class:`MeasurementFileError` naming the line (1-based, counting every line of
  the file) and the column, e.g. ``line 7, column 'value2': expected a number, got 'abc'``.

Writing produces this format with all six value columns and numbers in shortest round-trip
form (``repr``), so reading a written file gives back the same measurements exactly.

A *measuring plan* (:func:`format_plan_csv`) is this format with an ``id`` column and every value
cell empty: the operator fills in the values at the robot and uploads the same file.
:func:`parse_plan_csv` reads a plan, filled in or not (empty value cells are NaN).
"""

from __future__ import annotations

import csv
import io
import math
import os
import re
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from core.measurement_set import VALUE_COUNT, MeasurementError, MeasurementSet
from core.measurements import KINDS, check_kinds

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


#: The optional payload column's header.
PAYLOAD_COLUMN = "payload_kg"


@dataclass(frozen=True)
class MeasurementTable:
    """The rows of a measurement file or plan, with their ids and file lines.

    Attributes
    ----------
    ids : tuple of str, one per row (the ``id`` column, or the row index).
    lines : tuple of int, the 1-based file line of each row.
    q_deg : array, shape (N, n), joint readings in degrees.
    kinds : array, shape (N,), the measurement kinds.
    values : array, shape (N, 6), mm / degrees, NaN where a cell is empty or unused.
    payload_kg : array, shape (N,), the payload carried at each row, kg (0 without the
        ``payload_kg`` column or where its cell is empty).
    """

    ids: tuple[str, ...]
    lines: tuple[int, ...]
    q_deg: np.ndarray
    kinds: np.ndarray
    values: np.ndarray
    payload_kg: np.ndarray

    def measurement_set(self) -> MeasurementSet:
        """The rows as a :class:`MeasurementSet` (every value a kind uses must be present)."""
        return MeasurementSet(self.q_deg, self.kinds, self.values, self.payload_kg)


def _header(
    cells: list[str], line: int
) -> tuple[list[int], int, list[int], int | None, int | None]:
    """Column indices of q1..qn, measure, value1..valueK, id and payload_kg (None without)."""
    names = [c.strip().lower() for c in cells]
    q_cols: dict[int, int] = {}
    v_cols: dict[int, int] = {}
    measure = None
    id_col = None
    payload = None
    for col, name in enumerate(names):
        shown = cells[col].strip()
        if name == "id":
            if id_col is not None:
                raise MeasurementFileError("the column appears twice", line, shown)
            id_col = col
            continue
        if name == PAYLOAD_COLUMN:
            if payload is not None:
                raise MeasurementFileError("the column appears twice", line, shown)
            payload = col
            continue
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
                "unknown column; expected id, q1..qn, measure, value1..value6, payload_kg",
                line,
                shown,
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
        id_col,
        payload,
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
    return _parse(text, require_values=True).measurement_set()


def parse_measurement_table(text: str) -> MeasurementTable:
    """Measurements from CSV text with their ids and file lines (every value present)."""
    return _parse(text, require_values=True)


def parse_plan_csv(text: str) -> MeasurementTable:
    """A measuring plan (:func:`format_plan_csv`), its value cells filled in or empty (NaN)."""
    return _parse(text, require_values=False)


def _parse(text: str, require_values: bool) -> MeasurementTable:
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
    q_cols, m_col, v_cols, id_col, p_col = _header(header, header_line)
    names = [h.strip() for h in header]
    if len(numbered) == 1:
        raise MeasurementFileError("the file has a header but no measurements", header_line)
    n_meas = len(numbered) - 1
    q = np.empty((n_meas, len(q_cols)))
    values = np.full((n_meas, 6), np.nan)
    payload = np.zeros(n_meas)
    kinds = []
    ids: list[str] = []
    seen: dict[str, int] = {}
    for r, ((line, _), cells) in enumerate(zip(numbered[1:], rows[1:], strict=True)):
        if len(cells) > len(header) and any(c.strip() for c in cells[len(header) :]):
            raise MeasurementFileError(
                f"{len(cells)} fields, but the header has {len(header)} columns", line
            )
        cells = [c.strip() for c in cells] + [""] * (len(header) - len(cells))
        ident = str(r) if id_col is None else cells[id_col]
        if ident == "":
            raise MeasurementFileError("missing id", line, "id")
        if ident in seen:
            raise MeasurementFileError(
                f"id {ident!r} appears twice (first on line {seen[ident]})", line, "id"
            )
        seen[ident] = line
        ids.append(ident)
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
                if cell == "" and not require_values:
                    continue  # a plan's cell still to fill in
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
        if p_col is not None and cells[p_col] != "":
            payload[r] = _number(cells[p_col], line, names[p_col])
            if payload[r] < 0:
                raise MeasurementFileError(
                    f"expected a mass ≥ 0 kg, got {cells[p_col]!r}", line, names[p_col]
                )
        kinds.append(kind)
    return MeasurementTable(
        ids=tuple(ids),
        lines=tuple(line for line, _ in numbered[1:]),
        q_deg=q,
        kinds=np.array(kinds),
        values=values,
        payload_kg=payload,
    )


def _columns(n_joints: int, with_ids: bool, with_payload: bool = False) -> list[str]:
    return (
        (["id"] if with_ids else [])
        + [f"q{i}" for i in range(1, n_joints + 1)]
        + ["measure"]
        + [f"value{i}" for i in range(1, 7)]
        + ([PAYLOAD_COLUMN] if with_payload else [])
    )


def _check_ids(ids: Sequence[str] | None, n_rows: int) -> list[str] | None:
    if ids is None:
        return None
    out = [str(i) for i in ids]
    if len(out) != n_rows:
        raise MeasurementFileError(f"ids: expected {n_rows} ids (one per row), got {len(out)}")
    if len(set(out)) != len(out) or any(i == "" for i in out):
        raise MeasurementFileError("ids: expected unique, non-empty ids")
    return out


def format_measurements_csv(measurements: MeasurementSet, ids: Sequence[str] | None = None) -> str:
    """CSV text of ``measurements`` (header ``[id,]q1..qn,measure,value1..value6[,payload_kg]``),
    exact round trip; with ``ids`` (one per measurement) the ``id`` column comes first, and
    ``payload_kg`` comes last when some measurement carries a payload."""
    names = _check_ids(ids, measurements.n_measurements)
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    with_payload = measurements.has_payload
    writer.writerow(_columns(measurements.n_joints, names is not None, with_payload))
    payload = measurements.payload_kg
    for i in range(measurements.n_measurements):
        vals = measurements.value_list(i)
        writer.writerow(
            ([] if names is None else [names[i]])
            + [repr(float(v)) for v in measurements.q_deg[i]]
            + [str(measurements.kinds[i])]
            + [repr(v) for v in vals]
            + [""] * (6 - len(vals))
            + ([repr(float(payload[i]))] if with_payload and payload is not None else [])
        )
    return out.getvalue()


def expand_payloads(
    ids: Sequence[str], payload_kg: Sequence[Sequence[float]]
) -> tuple[np.ndarray, list[str], np.ndarray]:
    """The measuring rows of poses to be measured under K payloads each (a plan, a simulation).

    Returns ``(pose, row_ids, row_kg)``: for each row the index of its pose (array (N·K,)), its
    id (the pose id when K = 1, else ``<id>.p1 … <id>.pK``) and its payload (kg, (N·K,)).
    Raises MeasurementFileError unless every pose has the same K ≥ 1 masses ≥ 0 kg.
    """
    loads = [[float(m) for m in row] for row in payload_kg]
    if len(loads) != len(ids) or len({len(row) for row in loads}) != 1 or not loads[0]:
        raise MeasurementFileError("payload_kg: expected the same K ≥ 1 payloads per pose")
    if not all(math.isfinite(m) and m >= 0 for row in loads for m in row):
        raise MeasurementFileError("payload_kg: expected masses ≥ 0 kg")
    k = len(loads[0])
    pose = np.repeat(np.arange(len(ids)), k)
    row_ids = [
        str(ids[i]) if k == 1 else f"{ids[i]}.p{j}"
        for i in range(len(ids))
        for j in range(1, k + 1)
    ]
    return pose, row_ids, np.asarray(loads, dtype=float).reshape(-1)


def format_plan_csv(
    ids: Sequence[str],
    q_deg: np.ndarray,
    kinds: str | Sequence[str],
    payload_kg: Sequence[Sequence[float]] | None = None,
) -> str:
    """A measuring plan: the upload's CSV columns ``id,q1..qn,measure,value1..value6``, one row
    per pose in the given (measuring) order, every value cell empty.

    Parameters
    ----------
    ids : one unique id per pose.
    q_deg : array, shape (N, n), joint commands in degrees.
    kinds : the measurement kind of every pose, or one for all.
    payload_kg : optional, per pose the K payloads (kg) to measure it with: the plan gains the
        ``payload_kg`` column and K rows per pose, with ids ``<id>.p1 … <id>.pK`` when K > 1.
    """
    q = np.asarray(q_deg, dtype=float)
    if q.ndim != 2 or q.shape[0] == 0 or not np.all(np.isfinite(q)):
        raise MeasurementFileError(f"q: expected finite angles, shape (N, n), got {q.shape}")
    names = _check_ids(ids, q.shape[0]) or []
    kind_arr = check_kinds(kinds, q.shape[0])
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(_columns(q.shape[1], True, payload_kg is not None))
    if payload_kg is None:
        pose, row_ids, masses = np.arange(q.shape[0]), names, None
    else:
        pose, row_ids, masses = expand_payloads(names, payload_kg)
    for r, i in enumerate(pose):
        cells = [row_ids[r]] + [repr(float(v)) for v in q[i]] + [str(kind_arr[i])] + [""] * 6
        writer.writerow(cells if masses is None else [*cells, repr(float(masses[r]))])
    return out.getvalue()


def read_measurements_csv(path: str | os.PathLike[str]) -> MeasurementSet:
    """Read a measurement CSV file (:func:`parse_measurements_csv`)."""
    with open(path, encoding="utf-8", newline="") as fh:
        return parse_measurements_csv(fh.read())


def write_measurements_csv(measurements: MeasurementSet, path: str | os.PathLike[str]) -> None:
    """Write ``measurements`` as a CSV file (:func:`format_measurements_csv`)."""
    with open(path, "w", encoding="utf-8", newline="") as fh:
        fh.write(format_measurements_csv(measurements))
