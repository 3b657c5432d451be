"""The cell around the robot (issue 14): instrument, obstacle boxes, link radii, clearance, and
the measuring order's options. Shared by ``/v1/candidates`` and ``/v1/selections``.

Shapes only (lengths, finite numbers); the engine checks the meaning (range min < max, a
non-zero axis, 0 < half-angle < 90, box corners) and its 422 names the field, e.g.
``["body", "instrument", "range_mm"]``.
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import BaseModel, Field

from app.schemas.common import Frame, Measure, Number, Strict

Vector3 = Annotated[list[Number], Field(min_length=3, max_length=3)]


class TrackerSpec(Strict):
    """A laser tracker (base frame) and its reflector on the tool (API.md ``instrument``)."""

    type: Literal["tracker"] = Field(description="A laser tracker.")
    position_mm: Vector3 = Field(description="Tracker head in the robot base frame, mm.")
    range_mm: list[Number] = Field(
        [0.0, 40_000.0], min_length=2, max_length=2, description="Measuring range [min, max], mm."
    )
    reflector_mm: Vector3 = Field([0.0, 0.0, 0.0], description="Reflector centre, tool frame, mm.")
    reflector_axis: Vector3 = Field(
        [0.0, 0.0, 1.0], description="Reflector opening axis, tool frame (any non-zero length)."
    )
    half_angle_deg: Number = Field(
        30.0, description="Acceptance half-angle about the axis, degrees (0 < angle < 90)."
    )


class JigBox(Strict):
    """A measuring volume, base frame, mm."""

    min: Vector3 = Field(description="Lower corner x, y, z, mm.")
    max: Vector3 = Field(description="Upper corner x, y, z, mm.")


class JigSpec(Strict):
    """A fixed probe or calibration jig measuring the probe point inside a box."""

    type: Literal["jig"] = Field(description="A jig / fixed probe.")
    box: JigBox = Field(description="The measuring volume (base frame, mm).")
    measures: list[Measure] = Field(
        ["x", "y", "z"], min_length=1, max_length=5, description="Coordinate(s) it measures."
    )
    probe_mm: Vector3 = Field([0.0, 0.0, 0.0], description="The probed point, tool frame, mm.")


Instrument = Annotated[TrackerSpec | JigSpec, Field(discriminator="type")]


class ObstacleBox(Strict):
    """A box obstacle (floor, fixture, tracker stand): corners in its own frame, placed by
    ``frame`` in the base frame (identity: an axis-aligned box)."""

    name: str = Field("box", max_length=100, description="A label for reports.")
    min: Vector3 = Field(description="Lower corner in the box frame, mm.")
    max: Vector3 = Field(description="Upper corner in the box frame, mm.")
    frame: Frame = Field(default_factory=Frame, description="Box frame in the base frame.")


class CellFields(Strict):
    """Request fields describing the cell (mixed into candidates and selections requests)."""

    instrument: Instrument | None = Field(
        None, description="The instrument; returned poses are measurable with it."
    )
    obstacles: list[ObstacleBox] = Field(
        default_factory=list, max_length=100, description="Box obstacles (base frame, mm)."
    )
    link_radii_mm: list[Number] | Number | None = Field(
        None,
        description="Capsule radius per link (one per joint) or one for all, mm; with it, "
        "non-adjacent links are checked for self-collision.",
    )
    clearance_mm: Number = Field(0.0, ge=0, description="Least gap to obstacles and links, mm.")


class OrderOptions(Strict):
    """How to order the selected poses for measuring (joint-space travel time)."""

    joint_speed_deg_s: list[Number] | Number = Field(
        90.0,
        description="Speed limit per joint (or one for all), degrees per second (mm per second"
        " for a prismatic joint).",
    )
    home: list[Number] | None = Field(
        None, description="Home pose (degrees): the order starts and ends there."
    )
    time_limit_s: float = Field(1.0, gt=0, le=600, description="Solver time limit, seconds.")


class Rejected(BaseModel):
    """A pose the cell cannot measure, with its first failing reason."""

    id: str = Field(description="The pose's id.")
    reason: str = Field(
        description="joint_limits, range, facing, line_of_sight, self_collision or obstacle."
    )


class MeasuringOrder(BaseModel):
    """The selected poses in measuring order."""

    ids: list[str] = Field(description="Selected pose ids in measuring order.")
    travel_s: float = Field(description="Estimated travel time of that order, seconds.")
    selection_order_travel_s: float = Field(
        description="Travel time in selection order (same home rule), seconds."
    )
    improvement: float = Field(description="Fraction of travel time saved against it.")
    colliding_moves: list[list[str]] = Field(
        description="Moves [from id, to id] that collide at an interpolated step ('home')."
    )
    status: str = Field(description="Solver status.")
    warnings: list[str] = Field(description="Anything the client should know.")
