"""Request cell fields → the engine's :class:`core.feasibility.Cell`, and results → JSON.

A core :class:`core.errors.InputError` raised while building the cell names its field as a
dotted/indexed path (``"obstacles[2].max"``); it becomes a 422 at ``["body", "obstacles", 2,
"max"]``.
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import numpy as np

from app.errors import InputError
from app.plots import figure_cell_preview, png_bytes
from app.schemas.cell import CellFields, JigSpec, OrderOptions, TrackerSpec
from core.errors import InputError as CoreInputError
from core.feasibility import REASONS, Cell, Feasibility
from core.geometry import Box
from core.instrument import Jig, Tracker
from core.kinematics import tcp_positions
from core.ordering import MeasuringOrder
from core.robot import RobotModel

_PART = re.compile(r"([^.\[\]]+)|\[(\d+)\]")


def field_loc(field: str | None, prefix: tuple[str, ...] = ()) -> tuple[str | int, ...]:
    """``"obstacles[2].max"`` → ``("body", *prefix, "obstacles", 2, "max")``."""
    if not field:
        return ("body", *prefix)
    parts: list[str | int] = list(prefix)
    for name, index in _PART.findall(field):
        parts.append(int(index) if index else name)
    return ("body", *parts)


@contextmanager
def at_field(*prefix: str) -> Iterator[None]:
    """Re-raise a core input error as a 422 at its own field (under ``prefix``)."""
    try:
        yield
    except InputError:
        raise
    except ValueError as exc:
        # A core InputError, or the runner's picklable copy of one (same ``field``).
        field = getattr(exc, "field", None)
        if not isinstance(exc, CoreInputError) and not isinstance(field, str):
            raise
        message = getattr(exc, "message", None) or str(exc).removeprefix(f"{field}: ")
        raise InputError(field_loc(field, prefix), message) from exc


def has_cell(body: CellFields) -> bool:
    """Whether the request describes anything to check beyond the joint limits."""
    return bool(body.instrument is not None or body.obstacles or body.link_radii_mm is not None)


def core_cell(body: CellFields) -> Cell:
    """The engine's cell from the request (422 naming the field when a spec is malformed)."""
    with at_field():
        instrument: Tracker | Jig | None = None
        if isinstance(body.instrument, TrackerSpec):
            spec = body.instrument
            instrument = Tracker(
                position_mm=tuple(spec.position_mm),
                range_mm=tuple(spec.range_mm),
                reflector_mm=tuple(spec.reflector_mm),
                reflector_axis=tuple(spec.reflector_axis),
                half_angle_deg=spec.half_angle_deg,
            )
        elif isinstance(body.instrument, JigSpec):
            spec = body.instrument
            instrument = Jig(
                box_min_mm=tuple(spec.box.min),
                box_max_mm=tuple(spec.box.max),
                measures=tuple(spec.measures),
                probe_mm=tuple(spec.probe_mm),
            )
        boxes = tuple(
            Box(
                min_mm=tuple(b.min),
                max_mm=tuple(b.max),
                frame_mm=(b.frame.x, b.frame.y, b.frame.z),
                frame_rpy_deg=(b.frame.rx, b.frame.ry, b.frame.rz),
                name=b.name,
                field=f"obstacles[{i}]",
            )
            for i, b in enumerate(body.obstacles)
        )
        return Cell(
            link_radii_mm=0.0 if body.link_radii_mm is None else body.link_radii_mm,
            obstacles=boxes,
            clearance_mm=body.clearance_mm,
            instrument=instrument,
            self_collision=body.link_radii_mm is not None,
        )


def rejected_out(check: Feasibility, ids: list[str]) -> list[dict[str, str]]:
    """``[{"id", "reason"}]`` of the poses that fail."""
    return [{"id": i, "reason": r} for i, r in check.rejected(ids)]


def counts_out(counts: dict[str, int]) -> dict[str, int]:
    """Rejected counts, every reason present, in :data:`core.feasibility.REASONS` order."""
    return {r: int(counts.get(r, 0)) for r in REASONS}


def order_kwargs(options: OrderOptions) -> dict[str, Any]:
    """Keyword arguments of :func:`core.ordering.order_poses` from the request's options."""
    return {
        "joint_speed_deg_s": options.joint_speed_deg_s,
        "home_deg": options.home,
        "time_limit_s": options.time_limit_s,
    }


def order_out(order: MeasuringOrder, ids: list[str]) -> dict[str, Any]:
    """The response's ``order`` object; ``ids`` are the poses' ids in the given order."""

    def name(k: int) -> str:
        return "home" if k < 0 else ids[k]

    return {
        "ids": [ids[k] for k in order.order.tolist()],
        "travel_s": float(order.travel_s),
        "selection_order_travel_s": float(order.given_travel_s),
        "improvement": float(order.improvement),
        "colliding_moves": [[name(a), name(b)] for a, b in order.colliding_moves],
        "status": str(order.status),
        "warnings": list(order.warnings),
    }


def preview_png(model: RobotModel, request: dict[str, Any], result: dict[str, Any]) -> bytes:
    """The selection's cell preview (:func:`app.plots.figure_cell_preview`) as PNG bytes.

    Built from the stored request (candidates, instrument, obstacles) and response (selected
    ids in measuring order, rejected ids with reasons); TCP positions from the nominal model.
    """
    candidates = request.get("candidates", [])
    ids = [str(c.get("id", i)) for i, c in enumerate(candidates)]
    q = np.array([c["q"] for c in candidates], dtype=float).reshape(len(candidates), -1)
    tcp = tcp_positions(model, q) if len(candidates) else np.empty((0, 3))
    where = {pose_id: k for k, pose_id in enumerate(ids)}
    order = (result.get("order") or {}).get("ids") or result.get("selected", [])
    rejected: dict[str, list[int]] = {}
    rejected_items = result.get("rejected") or []  # null when no cell was given
    for item in rejected_items:
        rejected.setdefault(item["reason"], []).append(where[item["id"]])
    shown = set(order) | {item["id"] for item in rejected_items}
    others = [k for k, pose_id in enumerate(ids) if pose_id not in shown]
    cell = CellFields.model_validate(
        {k: request[k] for k in ("instrument", "obstacles") if k in request}
    )
    tracker = cell.instrument.position_mm if isinstance(cell.instrument, TrackerSpec) else None
    boxes = [(np.array(b.min), np.array(b.max)) for b in cell.obstacles if _axis_aligned(b)]
    fig = figure_cell_preview(
        tcp[others],
        tcp[[where[i] for i in order]] if order else np.empty((0, 3)),
        {reason: tcp[idx] for reason, idx in rejected.items()},
        tracker_mm=tracker,
        boxes=boxes,
    )
    return png_bytes(fig)


def _axis_aligned(box: Any) -> bool:
    frame = box.frame
    return not any((frame.x, frame.y, frame.z, frame.rx, frame.ry, frame.rz))
