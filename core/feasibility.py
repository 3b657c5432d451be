"""Can the cell measure these poses? Joint limits, instrument visibility and collisions at once.

A :class:`Cell` describes the robot's surroundings: link radii (capsules, :mod:`core.capsules`),
box obstacles (floor, fixture, tracker stand), a clearance margin, and the instrument
(:mod:`core.instrument`). :func:`check_poses` evaluates every check for N poses with array
arithmetic (one chain walk, one kernel call per link pair or box) and names, for each pose, the
first failing reason in the order of :data:`REASONS`:

1. ``joint_limits`` — a reading outside the joint's limits;
2. ``range`` — tracker: reflector distance outside ``range_mm``; jig: probe point outside its box;
3. ``facing`` — the angle between the reflector's opening axis and the beam to the tracker
   exceeds the half-angle (``axis · u < cos(half_angle)``, u the unit vector reflector → tracker);
4. ``line_of_sight`` — the beam segment reflector → tracker passes within a link's radius or
   through an obstacle box. The link that carries the reflector (the last one) is not tested: the
   reflector sits on it, and the facing test already rules out beams through the tool;
5. ``self_collision`` — two non-adjacent links closer than ``clearance_mm``;
6. ``obstacle`` — a link closer than ``clearance_mm`` to a box.

Pairs that already touch at the reference pose (the zero reading clipped into the limits, or
``reference_q_deg``) are exempt — a short wrist link always overlaps its neighbours' capsules and
a base stands on its floor; MoveIt's setup assistant disables such "default" collisions the same
way. They are listed in the result and its warnings.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from core.capsules import (
    LinkCapsules,
    link_capsules,
    nonadjacent_pairs,
    obstacle_clearance,
    pair_clearance,
)
from core.geometry import (
    Box,
    GeometryError,
    check_radii,
    least_box_gap,
    segment_box_distance,
    segment_distance,
)
from core.instrument import Instrument, Jig, Tracker
from core.robot import RobotModel
from core.vocabulary import Outcome

#: Why a pose is not measurable, in the order they are tested (the first failing one is named).
REASONS: tuple[str, ...] = (
    "joint_limits",
    "range",
    "facing",
    "line_of_sight",
    "self_collision",
    "obstacle",
)
#: Slack on joint limits (degrees) for readings that round-tripped through text.
_LIMIT_TOL_DEG = 1e-9
#: A beam closer than this (mm) to a box counts as touching it.
_SIGHT_TOL_MM = 1e-9


@dataclass(frozen=True)
class Cell:
    """The robot's surroundings.

    link_radii_mm : one capsule radius per link (mm), or one for all; 0 means bare segments.
    obstacles : box obstacles in the base frame.
    clearance_mm : required surface gap (mm, ≥ 0) between links and between links and boxes.
    instrument : a :class:`Tracker`, a :class:`Jig`, or None (no visibility checks).
    self_collision : test non-adjacent link pairs.
    reference_q_deg : the pose at which touching pairs are exempt (default: zeros within limits).
    """

    link_radii_mm: Sequence[float] | float = 0.0
    obstacles: tuple[Box, ...] = ()
    clearance_mm: float = 0.0
    instrument: Instrument | None = None
    self_collision: bool = True
    reference_q_deg: Sequence[float] | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "obstacles", tuple(self.obstacles))
        for i, box in enumerate(self.obstacles):
            if not isinstance(box, Box):
                raise GeometryError(f"expected a Box, got {type(box).__name__}", f"obstacles[{i}]")
        try:
            clearance = float(self.clearance_mm)
        except (TypeError, ValueError):
            raise GeometryError("expected a number (mm)", "clearance_mm") from None
        if not np.isfinite(clearance) or clearance < 0:
            raise GeometryError(f"expected a finite number ≥ 0 mm, got {clearance}", "clearance_mm")
        object.__setattr__(self, "clearance_mm", clearance)
        if self.instrument is not None and not isinstance(self.instrument, Tracker | Jig):
            raise GeometryError(
                f"expected a Tracker or a Jig, got {type(self.instrument).__name__}", "instrument"
            )


@dataclass(frozen=True, kw_only=True)
class Feasibility(Outcome):
    """Which of N poses the cell can measure, and why not.

    feasible : array (N,) bool.
    reason : array (N,) str, the first failing reason of :data:`REASONS` ("" when feasible).
    counts : {reason: number of poses whose first failing reason it is}, every reason present.
    distance_mm : array (N,), reflector–tracker distance (NaN without a tracker).
    facing_deg : array (N,), angle between the opening axis and the beam (NaN without a tracker).
    self_clearance_mm : array (N,), least gap between tested link pairs (inf when none; NaN
        when not evaluated, see ``short_circuit``).
    obstacle_clearance_mm : array (N,), least gap between links and boxes (inf when none; NaN
        when not evaluated).
    exempt_pairs : link pairs (1-based) exempt from self-collision (touching at the reference).
    exempt_obstacles : (box name, link) pairs exempt for the same reason.
    """

    feasible: np.ndarray
    reason: np.ndarray
    counts: dict[str, int]
    distance_mm: np.ndarray
    facing_deg: np.ndarray
    self_clearance_mm: np.ndarray
    obstacle_clearance_mm: np.ndarray
    exempt_pairs: tuple[tuple[int, int], ...] = ()
    exempt_obstacles: tuple[tuple[str, int], ...] = ()

    def rejected(self, ids: Sequence[str]) -> list[tuple[str, str]]:
        """``(id, reason)`` of every pose that fails, in pose order (``ids`` one per pose)."""
        return [(str(ids[int(i)]), str(self.reason[i])) for i in np.flatnonzero(~self.feasible)]


@dataclass(frozen=True)
class _Tested:
    """Segment pairs and (box, segment) pairs that are tested (not exempt at the reference)."""

    pairs: np.ndarray
    box_segments: tuple[np.ndarray, ...]
    exempt_pairs: tuple[tuple[int, int], ...]
    exempt_obstacles: tuple[tuple[str, int], ...]


def _reference(model: RobotModel, cell: Cell) -> np.ndarray:
    if cell.reference_q_deg is not None:
        return model.check_q(cell.reference_q_deg, "reference_q_deg")
    limits = model.joint_limits_deg()
    return np.clip(np.zeros(model.n_joints), limits[:, 0], limits[:, 1])[None, :]


def _tested(model: RobotModel, cell: Cell, radii: np.ndarray) -> _Tested:
    ref = link_capsules(model, _reference(model, cell), radii)
    pairs = nonadjacent_pairs(ref.link) if cell.self_collision else np.empty((0, 2), dtype=int)
    touching = pair_clearance(ref, pairs)[:, 0] < cell.clearance_mm
    exempt_pairs = sorted(
        {(int(ref.link[i]) + 1, int(ref.link[j]) + 1) for i, j in pairs[touching]}
    )
    box_gap = obstacle_clearance(ref, cell.obstacles)[:, :, 0]  # (B, S)
    keep = tuple(np.flatnonzero(gap >= cell.clearance_mm) for gap in box_gap)
    exempt_obstacles = sorted(
        {
            (box.name, int(ref.link[s]) + 1)
            for b, box in enumerate(cell.obstacles)
            for s in np.flatnonzero(box_gap[b] < cell.clearance_mm)
        }
    )
    return _Tested(pairs[~touching], keep, tuple(exempt_pairs), tuple(exempt_obstacles))


def _least(values: np.ndarray, n: int) -> np.ndarray:
    return values.min(axis=0) if values.shape[0] else np.full(n, np.inf)


def collision_free(model: RobotModel, q_deg: np.ndarray, cell: Cell) -> np.ndarray:
    """Poses (N, n) free of self-collision and obstacle contact (no joint or visibility test).

    The check applied to interpolated steps of a move (:mod:`core.ordering`); shape (N,) bool.
    """
    radii = check_radii(cell.link_radii_mm, model.n_joints, "link_radii_mm")
    tested = _tested(model, cell, radii)
    caps = link_capsules(model, q_deg, radii)
    ok = _least(pair_clearance(caps, tested.pairs), caps.tcp.shape[0]) >= cell.clearance_mm
    return ok & (_box_gap(caps, cell, tested, cell.clearance_mm) >= cell.clearance_mm)


def _box_gap(
    caps: LinkCapsules, cell: Cell, tested: _Tested, threshold: float | None = None
) -> np.ndarray:
    n = caps.tcp.shape[0]
    out = np.full(n, np.inf)
    for box, segs in zip(cell.obstacles, tested.box_segments, strict=True):
        if segs.size:
            gap = least_box_gap(caps.start[segs], caps.end[segs], caps.radius[segs], box, threshold)
            out = np.minimum(out, gap)
    return out


def _tracker_view(
    caps: LinkCapsules, tracker: Tracker
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """In range, facing, distance (mm) and facing angle (deg) per pose."""
    reflector = caps.tool_point(np.array(tracker.reflector_mm))
    axis = caps.tool_vector(np.array(tracker.reflector_axis))
    beam = np.asarray(tracker.position_mm) - reflector
    distance = np.linalg.norm(beam, axis=1)
    unit = beam / np.where(distance > 0, distance, 1.0)[:, None]
    cos = np.clip(np.einsum("nk,nk->n", unit, axis), -1.0, 1.0)
    lo, hi = tracker.range_mm
    in_range = (distance >= lo) & (distance <= hi)
    return in_range, cos >= tracker.cos_half_angle, distance, np.degrees(np.arccos(cos))


def _sight_clear(caps: LinkCapsules, tracker: Tracker, cell: Cell) -> np.ndarray:
    """Whether the beam reflector → tracker misses every link but the last and every box."""
    reflector = caps.tool_point(np.array(tracker.reflector_mm))
    others = np.flatnonzero(caps.link < caps.n_links - 1)
    target = np.broadcast_to(np.asarray(tracker.position_mm), reflector.shape)
    gap = segment_distance(reflector, target, caps.start[others], caps.end[others])
    clear = np.all(gap >= caps.radius[others, None], axis=0)
    for box in cell.obstacles:
        clear &= segment_box_distance(reflector, target, box) > _SIGHT_TOL_MM
    return clear


def check_poses(
    model: RobotModel, q_deg: np.ndarray, cell: Cell, short_circuit: bool = True
) -> Feasibility:
    """Test N poses against the joint limits, the instrument and collisions (module docstring).

    Parameters
    ----------
    model : the robot.
    q_deg : array, shape (N, n), joint readings in degrees.
    cell : the surroundings.
    short_circuit : evaluate line of sight and collisions only for poses that passed the
        earlier checks (the named reason is the same; clearances are NaN where not evaluated).
        False evaluates every check for every pose.

    Returns
    -------
    Feasibility with per-pose reasons and counts by reason.
    """
    start = time.perf_counter()
    q = model.check_q(q_deg)
    n = q.shape[0]
    radii = check_radii(cell.link_radii_mm, model.n_joints, "link_radii_mm")
    tested = _tested(model, cell, radii)
    caps = link_capsules(model, q, radii)
    limits = model.joint_limits_deg()
    fails = {
        "joint_limits": np.any(
            (q < limits[:, 0] - _LIMIT_TOL_DEG) | (q > limits[:, 1] + _LIMIT_TOL_DEG), axis=1
        )
    }
    distance = facing_deg = np.full(n, np.nan)
    no = np.zeros(n, dtype=bool)
    fails.update(range=no, facing=no, line_of_sight=no.copy())
    if isinstance(cell.instrument, Tracker):
        in_range, facing, distance, facing_deg = _tracker_view(caps, cell.instrument)
        fails.update(range=~in_range, facing=~facing)
    elif isinstance(cell.instrument, Jig):
        jig = cell.instrument
        probe = caps.tool_point(np.array(jig.probe_mm))
        inside = np.all((probe >= jig.box_min_mm) & (probe <= jig.box_max_mm), axis=1)
        fails["range"] = ~inside

    def alive() -> np.ndarray:
        # Later (costlier) checks only where no earlier one failed, unless asked for all.
        if not short_circuit:
            return np.arange(n)
        return np.flatnonzero(~np.any([fails[r] for r in fails], axis=0))

    if isinstance(cell.instrument, Tracker):
        idx = alive()
        fails["line_of_sight"][idx] = ~_sight_clear(caps.take(idx), cell.instrument, cell)
    idx = alive()
    sub = caps.take(idx)
    self_gap = np.full(n, np.nan)
    box_gap = np.full(n, np.nan)
    self_gap[idx] = _least(pair_clearance(sub, tested.pairs), idx.size)
    box_gap[idx] = _box_gap(sub, cell, tested)
    fails["self_collision"] = self_gap < cell.clearance_mm
    fails["obstacle"] = box_gap < cell.clearance_mm
    stacked = np.stack([fails[r] for r in REASONS])  # (R, N)
    failed = stacked.any(axis=0)
    first = np.argmax(stacked, axis=0)
    reason = np.where(failed, np.array(REASONS)[first], "")
    counts = {r: int(np.count_nonzero(reason == r)) for r in REASONS}
    warnings = []
    if tested.exempt_pairs:
        warnings.append(
            "self-collision not tested between links "
            + ", ".join(f"{i}–{j}" for i, j in tested.exempt_pairs)
            + " (their capsules touch at the reference pose)"
        )
    if tested.exempt_obstacles:
        warnings.append(
            "obstacle contact not tested for "
            + ", ".join(f"{b} / link {k}" for b, k in tested.exempt_obstacles)
            + " (they touch at the reference pose)"
        )
    n_ok = int(np.count_nonzero(~failed))
    return Feasibility(
        feasible=np.asarray(~failed),
        reason=reason,
        counts=counts,
        distance_mm=distance,
        facing_deg=facing_deg,
        self_clearance_mm=self_gap,
        obstacle_clearance_mm=box_gap,
        exempt_pairs=tested.exempt_pairs,
        exempt_obstacles=tested.exempt_obstacles,
        status="converged",
        message=f"{n_ok} of {n} poses are measurable",
        elapsed_s=time.perf_counter() - start,
        warnings=tuple(warnings),
    )
