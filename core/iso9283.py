"""ISO 9283 pose accuracy and repeatability: the test poses, and AP / RP from repeated measurements.

Definitions (ISO 9283:1998, *Manipulating industrial robots — Performance criteria and related
test methods*, §6.8 test positions, §7.2 pose accuracy, §7.2.2 pose repeatability; cited in
docs/iso9283.md):

* **Test cube.** The cube of the largest volume inside the working space with edges parallel to
  the base frame. Here the working space is sampled: :data:`SAMPLES` quasi-random joint readings
  within the limits (:func:`core.candidates.generate_candidates`) give TCP positions; the bounding
  box of those positions is divided into cells of edge ``extent / GRID_CELLS``; a cell is *inside*
  when it and its 26 neighbours each hold at least one reachable TCP (the neighbour rule keeps
  the cube a cell away from the sampled boundary). The largest cube of inside cells is found by
  bisection on its edge, each edge tested on a 3-D summed-volume table (a cube of k cells fits
  where its k³ cells are all inside); among the places it fits, the one nearest the centroid of
  the places is taken. An optional ``box`` restricts the samples to the region of use (ISO: "the
  portion of the working space with the greatest anticipated use").
* **Test plane and poses.** The diagonal plane through the cube's bottom edge C1–C2 (along x at
  y_min, z_min) and the opposite top edge C7–C8 (at y_max, z_max). P1 is the intersection of the
  plane's diagonals (the cube's centre); P2…P5 lie on the diagonals at 10 % of the diagonal's
  length from the corners C1, C2, C7, C8. Every pose keeps one orientation: of the TCP
  orientations of the :data:`ORIENTATIONS` samples nearest P1, the first with which most poses
  are reached; joint readings come from the compensation solver (damped least squares,
  :func:`core.compensation.compensate`) started at each pose's nearest sample.
* **Pose accuracy** (eq. 7.2.1): for n attained poses ``(x_j, y_j, z_j, a_j, b_j, c_j)`` at a
  command ``(x_c, y_c, z_c, a_c, b_c, c_c)``, ``x̄ = (1/n) Σ x_j`` (also ȳ, z̄, ā, b̄, c̄) and
  ``AP_P = sqrt((x̄ − x_c)² + (ȳ − y_c)² + (z̄ − z_c)²)``, ``AP_x = x̄ − x_c``, ``AP_y``, ``AP_z``;
  ``AP_a = ā − a_c``, ``AP_b = b̄ − b_c``, ``AP_c = c̄ − c_c``.
* **Pose repeatability** (eq. 7.2.2): ``RP_l = l̄ + 3 S_l`` with ``l_j = sqrt((x_j − x̄)² +
  (y_j − ȳ)² + (z_j − z̄)²)``, ``l̄ = (1/n) Σ l_j``, ``S_l = sqrt(Σ (l_j − l̄)² / (n − 1))``;
  orientation ``RP_a = ± 3 S_a``, ``S_a = sqrt(Σ (a_j − ā)² / (n − 1))`` (also b, c).

Orientation angles a, b, c are the frame's rx, ry, rz (CONVENTIONS.md: ``Rz(rz)·Ry(ry)·Rx(rx)``,
degrees); each attained angle is taken relative to its command, wrapped to (−180°, 180°], so that
means do not jump at ±180°. The standard asks for n = 30 cycles; fewer are accepted (n ≥ 2).
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.ndimage

from core.candidates import generate_candidates
from core.compensation import compensate
from core.errors import InputError
from core.frames import rpy_rad_from_matrix
from core.kinematics import forward_kinematics
from core.robot import RobotModel
from core.vocabulary import Outcome

#: Joint readings sampled to map the working space.
SAMPLES = 2**15
#: Cells along the longest side of the sampled bounding box.
GRID_CELLS = 24
#: P2…P5 lie this fraction of the diagonal from the corners (ISO 9283: 10 % ± 2 %).
CORNER_FRACTION = 0.10
#: Orientations tried for the test poses (those of the samples nearest P1).
ORIENTATIONS = 16
#: Cycles the standard asks for.
STANDARD_CYCLES = 30


class Iso9283Error(InputError):
    """An ISO 9283 request is malformed (poses, cycles, box)."""


@dataclass(frozen=True, kw_only=True)
class IsoTestPoses(Outcome):
    """The ISO 9283 test cube, plane and poses P1…P5.

    cube_min_mm : (3,), the cube's lowest corner (base frame, mm).
    edge_mm : the cube's edge length (mm).
    plane_corners_mm : (4, 3), C1, C2, C7, C8.
    frames : (5, 6), P1…P5 as frames (x, y, z mm; rx, ry, rz degrees).
    q_deg : (5, n), joint readings reaching them (degrees).
    reachable : (5,) bool, the solver met its tolerances within the joint limits.
    """

    cube_min_mm: np.ndarray
    edge_mm: float
    plane_corners_mm: np.ndarray
    frames: np.ndarray
    q_deg: np.ndarray
    reachable: np.ndarray


@dataclass(frozen=True)
class PoseCharacteristics:
    """AP and RP of one commanded pose (mm, degrees; NaN for orientation without it)."""

    ap_p: float
    ap_x: float
    ap_y: float
    ap_z: float
    ap_a: float
    ap_b: float
    ap_c: float
    rp_l: float
    rp_a: float
    rp_b: float
    rp_c: float
    cycles: int


@dataclass(frozen=True, kw_only=True)
class PoseAccuracy(Outcome):
    """ISO 9283 characteristics of every commanded pose, in command order."""

    poses: tuple[PoseCharacteristics, ...]


def _largest_cube(inside: np.ndarray) -> tuple[int, np.ndarray]:
    """Largest k and every lowest cell index (M, 3) where a k³ block of ``inside`` fits."""
    table = np.zeros(tuple(s + 1 for s in inside.shape), dtype=np.int64)
    table[1:, 1:, 1:] = inside.astype(np.int64).cumsum(0).cumsum(1).cumsum(2)

    def fits(k: int) -> np.ndarray:
        s = table
        e = slice(k, None)
        b = slice(None, -k)
        count = (
            s[e, e, e]
            - s[b, e, e]
            - s[e, b, e]
            - s[e, e, b]
            + s[b, b, e]
            + s[b, e, b]
            + s[e, b, b]
            - s[b, b, b]
        )
        return np.argwhere(count == k**3)

    lo, hi = 0, min(inside.shape)
    while lo < hi:  # largest k with a fit; fitting is monotone in k
        mid = (lo + hi + 1) // 2
        if fits(mid).size:
            lo = mid
        else:
            hi = mid - 1
    return lo, (fits(lo) if lo else np.empty((0, 3), dtype=int))


def _inside_cells(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Cells holding a point, kept when all 26 neighbours do too; origin (3,) and edge h."""
    lo, hi = points.min(axis=0), points.max(axis=0)
    h = float((hi - lo).max()) / GRID_CELLS
    shape = np.maximum(np.ceil((hi - lo) / h).astype(int), 1)
    idx = np.minimum(((points - lo) / h).astype(int), shape - 1)
    occupied = np.zeros(shape, dtype=bool)
    occupied[idx[:, 0], idx[:, 1], idx[:, 2]] = True
    inside = scipy.ndimage.binary_erosion(occupied, np.ones((3, 3, 3), bool), border_value=0)
    return inside, lo, h


def iso_test_poses(
    model: RobotModel,
    seed: int = 0,
    box_min_mm: Sequence[float] | None = None,
    box_max_mm: Sequence[float] | None = None,
    samples: int = SAMPLES,
) -> IsoTestPoses:
    """The ISO 9283 test cube and poses P1…P5 of ``model`` (module docstring)."""
    start = time.perf_counter()
    cand = generate_candidates(
        model, samples, seed=seed, box_min_mm=box_min_mm, box_max_mm=box_max_mm
    )
    t = forward_kinematics(model, cand.q_deg)
    points = t[:, :3, 3]
    inside, origin, h = _inside_cells(points)
    k, places = _largest_cube(inside)
    if k == 0:
        raise Iso9283Error(
            "no cube fits inside the sampled working space (too few samples or too small a box)",
            field="box" if box_min_mm is not None else "samples",
        )
    centres = origin + (places + k / 2.0) * h
    pick = int(np.argmin(np.linalg.norm(centres - centres.mean(axis=0), axis=1)))
    cube_min = origin + places[pick] * h
    edge = k * h
    x0, y0, z0 = cube_min
    x1, y1, z1 = cube_min + edge
    corners = np.array([[x0, y0, z0], [x1, y0, z0], [x1, y1, z1], [x0, y1, z1]])
    centre = corners.mean(axis=0)
    opposite = corners[[2, 3, 0, 1]]
    near = corners + CORNER_FRACTION * (opposite - corners)
    positions = np.vstack([centre, near])
    # Orientation: of the ORIENTATIONS samples nearest P1, the first that reaches most poses
    # (one batched solve over every orientation × pose, each started at its nearest sample).
    dist = np.linalg.norm(points[None, :, :] - positions[:, None, :], axis=2)
    nearest = np.argmin(dist, axis=1)
    tried = np.argsort(dist[0])[:ORIENTATIONS]
    rpy = np.degrees(rpy_rad_from_matrix(t[tried, :3, :3]))  # (K, 3)
    frames_all = np.concatenate(
        [np.repeat(positions[None], len(tried), axis=0), np.repeat(rpy[:, None], 5, axis=1)],
        axis=2,
    ).reshape(-1, 6)
    starts = np.tile(cand.q_deg[nearest], (len(tried), 1))
    comp = compensate(model, targets_frames=frames_all, q_nominal_deg=starts)
    ok = (comp.reachable & comp.within_limits).reshape(len(tried), 5)
    best = int(np.argmax(ok.sum(axis=1)))
    frames = frames_all.reshape(len(tried), 5, 6)[best]
    reachable = ok[best]
    q_sol = comp.q_deg.reshape(len(tried), 5, -1)[best]
    warnings: tuple[str, ...] = ()
    if not reachable.all():
        # Fallback: each missed pose takes the orientation of its own nearest sample.
        miss = np.flatnonzero(~reachable)
        own = np.degrees(rpy_rad_from_matrix(t[nearest[miss], :3, :3]))
        frames[miss, 3:] = own
        again = compensate(
            model, targets_frames=frames[miss], q_nominal_deg=cand.q_deg[nearest[miss]]
        )
        q_sol[miss] = again.q_deg
        reachable[miss] = again.reachable & again.within_limits
        warnings = (
            f"P{', P'.join(str(i + 1) for i in miss)} are not reachable with the common "
            "orientation; they keep the orientation of a nearby sampled pose",
        )
    if not reachable.all():
        warnings += (
            f"P{', P'.join(str(i + 1) for i in np.flatnonzero(~reachable))} not reached within "
            "the joint limits; give a smaller box",
        )
    return IsoTestPoses(
        status="converged" if reachable.all() else "partial",
        message=f"cube of edge {edge:.1f} mm from {samples} sampled poses ({k} cells of "
        f"{h:.1f} mm)",
        elapsed_s=time.perf_counter() - start,
        warnings=warnings,
        cube_min_mm=cube_min,
        edge_mm=float(edge),
        plane_corners_mm=corners,
        frames=frames,
        q_deg=q_sol,
        reachable=reachable,
    )


def _check_poses(commanded: object, attained: object) -> tuple[np.ndarray, np.ndarray]:
    try:
        cmd = np.asarray(commanded, dtype=float)
        att = np.asarray(attained, dtype=float)
    except (TypeError, ValueError):
        raise Iso9283Error("expected numbers", field="attained") from None
    if cmd.ndim != 2 or cmd.shape[1] not in (3, 6) or cmd.shape[0] == 0:
        raise Iso9283Error(
            f"expected shape (P, 3) positions or (P, 6) frames, got {cmd.shape}", field="commanded"
        )
    if att.ndim != 3 or att.shape[0] != cmd.shape[0] or att.shape[2] not in (3, 6):
        raise Iso9283Error(
            f"expected shape ({cmd.shape[0]}, n, 3 or 6): per commanded pose n attained poses, "
            f"got {att.shape}",
            field="attained",
        )
    if att.shape[1] < 2:
        raise Iso9283Error("expected at least 2 cycles per pose", field="attained")
    for name, arr in (("commanded", cmd), ("attained", att)):
        bad = np.argwhere(~np.isfinite(arr))
        if bad.size:
            where = "".join(f"[{int(v)}]" for v in bad[0])
            raise Iso9283Error("expected a finite number", field=f"{name}{where}")
    return cmd, att


def pose_accuracy(commanded: np.ndarray, attained: np.ndarray) -> PoseAccuracy:
    """ISO 9283 AP and RP (module docstring) of P commanded poses.

    Parameters
    ----------
    commanded : (P, 3) positions (mm) or (P, 6) frames (mm, degrees).
    attained : (P, n, 3) or (P, n, 6), the n measured poses of each command (cycles); orientation
        figures need frames in both.
    """
    start = time.perf_counter()
    cmd, att = _check_poses(commanded, attained)
    n = att.shape[1]
    mean = att[:, :, :3].mean(axis=1)
    ap_xyz = mean - cmd[:, :3]
    ap_p = np.linalg.norm(ap_xyz, axis=1)
    l = np.linalg.norm(att[:, :, :3] - mean[:, None, :], axis=2)
    rp_l = l.mean(axis=1) + 3.0 * l.std(axis=1, ddof=1)
    if cmd.shape[1] == 6 and att.shape[2] == 6:
        dev = (att[:, :, 3:] - cmd[:, None, 3:] + 180.0) % 360.0 - 180.0
        ap_abc = dev.mean(axis=1)
        rp_abc = 3.0 * dev.std(axis=1, ddof=1)
    else:
        ap_abc = rp_abc = np.full((cmd.shape[0], 3), math.nan)
    poses = tuple(
        PoseCharacteristics(
            ap_p=float(ap_p[i]),
            ap_x=float(ap_xyz[i, 0]),
            ap_y=float(ap_xyz[i, 1]),
            ap_z=float(ap_xyz[i, 2]),
            ap_a=float(ap_abc[i, 0]),
            ap_b=float(ap_abc[i, 1]),
            ap_c=float(ap_abc[i, 2]),
            rp_l=float(rp_l[i]),
            rp_a=float(rp_abc[i, 0]),
            rp_b=float(rp_abc[i, 1]),
            rp_c=float(rp_abc[i, 2]),
            cycles=n,
        )
        for i in range(cmd.shape[0])
    )
    warnings = (
        ()
        if n >= STANDARD_CYCLES
        else (f"{n} cycles per pose; ISO 9283 asks for {STANDARD_CYCLES}",)
    )
    return PoseAccuracy(
        status="converged",
        message=f"{cmd.shape[0]} poses × {n} cycles",
        elapsed_s=time.perf_counter() - start,
        warnings=warnings,
        poses=poses,
    )
