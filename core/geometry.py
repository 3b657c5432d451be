"""Distance kernels for collision and line-of-sight checks, vectorized over poses.

Every robot link is a *capsule* (a segment swept by a sphere of radius r), every obstacle an
oriented *box*. Two capsules are apart by ``dist(segment_1, segment_2) − r_1 − r_2``; a capsule
and a box by ``dist(segment, box) − r``; a line of sight is a segment that must stay clear of
both. The kernels take endpoint arrays of any leading shape ``(..., 3)`` (in practice
``(pairs, N, 3)``), so that one call covers every pose and every link pair: no Python loop per
pose.

Why by hand: python-fcl and trimesh's collision manager test one pair of objects per call (a
Python loop over 10,000 poses × 15 link pairs, about a second per thousand poses), and no
maintained library vectorizes segment–segment or segment–box distances over arrays of poses.
The kernels below are short, exact closed forms, tested against brute-force sampling.

* Segment–segment: Ericson, *Real-Time Collision Detection* (2005), §5.1.9 ("closest points of
  two line segments"), including its degenerate (point) and parallel cases.
* Segment–box: in the box's frame the squared distance ``f(t) = Σ_k max(|p_k(t)| − h_k, 0)²`` of
  the segment point ``p(t) = p0 + t·d`` is convex and piecewise quadratic in ``t``, with breaks
  where a coordinate crosses a face plane (``p_k(t) = ±h_k``). Its minimum over ``[0, 1]`` is the
  least of the exact minima over the (at most 7) pieces.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from core.errors import InputError
from core.frames import matrix_from_rpy_rad

#: Squared length (mm²) under which a segment is treated as a point.
_POINT_EPS = 1e-12
#: Bounds closer than this (mm) are taken as the exact distance.
_BOUND_TOL_MM = 1e-9


class GeometryError(InputError):
    """An obstacle, a link radius or a clearance is malformed."""


def _vector(value: object, field: str, size: int = 3) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise GeometryError(f"expected {size} numbers", field) from None
    if arr.shape != (size,):
        raise GeometryError(f"expected {size} numbers, got shape {arr.shape}", field)
    if not np.all(np.isfinite(arr)):
        raise GeometryError(f"expected finite numbers, got {arr.tolist()}", field)
    return arr


@dataclass(frozen=True)
class Box:
    """An oriented box obstacle (floor, fixture, tracker stand), base frame.

    ``min_mm``, ``max_mm`` : corners (x, y, z, mm) in the box's own frame; ``frame_rpy_deg`` and
    ``frame_mm`` place that frame in the base frame as ``Trans(frame_mm) · Rz Ry Rx`` (degrees,
    CONVENTIONS.md), identity by default, i.e. an axis-aligned box. ``name`` labels it in reports.
    ``field`` is the request path used in error messages.
    """

    min_mm: tuple[float, float, float]
    max_mm: tuple[float, float, float]
    frame_mm: tuple[float, float, float] = (0.0, 0.0, 0.0)
    frame_rpy_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)
    name: str = "box"
    field: str = "obstacles[0]"

    def __post_init__(self) -> None:
        lo = _vector(self.min_mm, f"{self.field}.min")
        hi = _vector(self.max_mm, f"{self.field}.max")
        bad = np.flatnonzero(lo >= hi)
        if bad.size:
            k = int(bad[0])
            raise GeometryError(
                f"{'xyz'[k]} must be larger than min's ({hi[k]} <= {lo[k]} mm)",
                f"{self.field}.max",
            )
        origin = _vector(self.frame_mm, f"{self.field}.frame_mm")
        rpy = _vector(self.frame_rpy_deg, f"{self.field}.frame_rpy_deg")
        for name, arr in (("min_mm", lo), ("max_mm", hi), ("frame_mm", origin)):
            object.__setattr__(self, name, tuple(float(v) for v in arr))
        object.__setattr__(self, "frame_rpy_deg", tuple(float(v) for v in rpy))

    @property
    def rotation(self) -> np.ndarray:
        """Box axes in the base frame, columns, shape (3, 3)."""
        return matrix_from_rpy_rad(np.radians(self.frame_rpy_deg))

    @property
    def center_mm(self) -> np.ndarray:
        """Box centre in the base frame, mm, shape (3,)."""
        local = 0.5 * (np.asarray(self.min_mm) + np.asarray(self.max_mm))
        return np.asarray(self.frame_mm) + self.rotation @ local

    @property
    def half_mm(self) -> np.ndarray:
        """Half extents along the box axes, mm, shape (3,)."""
        return 0.5 * (np.asarray(self.max_mm) - np.asarray(self.min_mm))

    def to_local(self, points: np.ndarray) -> np.ndarray:
        """Base-frame points (..., 3) to coordinates along the box axes about its centre."""
        shifted = np.asarray(points, dtype=float) - self.center_mm
        if self.frame_rpy_deg == (0.0, 0.0, 0.0):  # axis-aligned: no rotation to apply
            return shifted
        return shifted @ self.rotation


def segment_distance(p1: np.ndarray, q1: np.ndarray, p2: np.ndarray, q2: np.ndarray) -> np.ndarray:
    """Least distance between segments ``[p1, q1]`` and ``[p2, q2]`` (Ericson §5.1.9).

    Parameters
    ----------
    p1, q1, p2, q2 : arrays, shape (..., 3), mm (broadcast against each other).

    Returns
    -------
    array, shape (...,), mm. Degenerate segments (points) and parallel segments are exact.
    """
    d1 = q1 - p1
    d2 = q2 - p2
    r = p1 - p2
    a = np.einsum("...k,...k->...", d1, d1)
    e = np.einsum("...k,...k->...", d2, d2)
    f = np.einsum("...k,...k->...", d2, r)
    c = np.einsum("...k,...k->...", d1, r)
    b = np.einsum("...k,...k->...", d1, d2)
    a_pt = a <= _POINT_EPS
    e_pt = e <= _POINT_EPS
    a_s = np.where(a_pt, 1.0, a)
    e_s = np.where(e_pt, 1.0, e)
    denom = a * e - b * b
    # Non-parallel: the closest point of the infinite lines, clamped; parallel: any s, take 0.
    parallel = denom <= 1e-12 * a_s * e_s
    s = np.where(parallel, 0.0, np.clip((b * f - c * e) / np.where(parallel, 1.0, denom), 0, 1))
    t = (b * s + f) / e_s
    # t outside [0, 1]: clamp it and recompute s for the clamped t (Ericson's second step).
    low, high = t < 0.0, t > 1.0
    s = np.where(low, np.clip(-c / a_s, 0, 1), np.where(high, np.clip((b - c) / a_s, 0, 1), s))
    t = np.clip(t, 0.0, 1.0)
    # Degenerate segments: the point's projection on the other segment.
    s = np.where(e_pt, np.clip(-c / a_s, 0, 1), s)
    t = np.where(e_pt, 0.0, t)
    t = np.where(a_pt, np.clip(f / e_s, 0, 1), t)
    s = np.where(a_pt, 0.0, s)
    t = np.where(a_pt & e_pt, 0.0, t)
    gap = r + s[..., None] * d1 - t[..., None] * d2
    return np.sqrt(np.einsum("...k,...k->...", gap, gap))


def segment_box_distance(p: np.ndarray, q: np.ndarray, box: Box) -> np.ndarray:
    """Least distance between segments ``[p, q]`` and a solid box (0 when they touch or cross).

    Exact: the squared distance is convex piecewise quadratic along the segment (module
    docstring); each piece's minimum is its vertex clamped to the piece.

    Parameters
    ----------
    p, q : arrays, shape (..., 3), mm, base frame.
    box : the obstacle.

    Returns
    -------
    array, shape (...,), mm.
    """
    p0 = box.to_local(p)
    d = box.to_local(q) - p0
    h = box.half_mm
    shape = p0.shape[:-1]
    # Break points where p_k(t) = ±h_k, inside (0, 1); pieces between sorted breaks.
    with np.errstate(divide="ignore", invalid="ignore"):
        safe = np.where(np.abs(d) > 1e-15, d, np.nan)
        cross = np.concatenate([(h - p0) / safe, (-h - p0) / safe], axis=-1)
    cross = np.where(np.isfinite(cross), np.clip(cross, 0.0, 1.0), 0.0)
    ends = np.broadcast_to(np.array([0.0, 1.0]), shape + (2,))
    breaks = np.sort(np.concatenate([ends, cross], axis=-1), axis=-1)  # (..., 8)
    t_lo, t_hi = breaks[..., :-1], breaks[..., 1:]  # (..., 7)
    mid = 0.5 * (t_lo + t_hi)
    p_mid = p0[..., None, :] + mid[..., None] * d[..., None, :]  # (..., 7, 3)
    # On a piece each coordinate is above, below or within its slab: f = Σ (c_k + t d_k)².
    above = p_mid > h
    below = p_mid < -h
    c = np.where(above, p0[..., None, :] - h, np.where(below, p0[..., None, :] + h, 0.0))
    dd = np.where(above | below, d[..., None, :], 0.0)
    quad = np.einsum("...k,...k->...", dd, dd)
    lin = np.einsum("...k,...k->...", c, dd)
    const = np.einsum("...k,...k->...", c, c)
    with np.errstate(divide="ignore", invalid="ignore"):
        vertex = np.where(quad > 0.0, -lin / quad, t_lo)
    t = np.clip(vertex, t_lo, t_hi)
    f = quad * t * t + 2.0 * lin * t + const
    return np.sqrt(np.maximum(f.min(axis=-1), 0.0))


def least_box_gap(
    p: np.ndarray,
    q: np.ndarray,
    radius: np.ndarray,
    box: Box,
    threshold: float | None = None,
) -> np.ndarray:
    """Per pose, the least surface gap ``min_s (dist(segment_s, box) − radius_s)`` in mm.

    Same value as the exact kernel over every segment, but :func:`segment_box_distance` runs
    only where it can change the minimum: ``norm(slab gaps)`` bounds a segment's distance from
    below (every point's excess over a slab is at least the segment's gap to it) and its nearer
    endpoint from above; a segment whose lower bound is not below the pose's least upper bound,
    or whose bounds agree, needs no exact evaluation (most of them, for floors and far boxes).

    Parameters
    ----------
    p, q : arrays, shape (S, N, 3), segment endpoints, mm, base frame.
    radius : array, shape (S,), mm.
    box : the obstacle.
    threshold : when given, only a decision is wanted: values below it are exact, values at or
        above it are lower bounds (no exact evaluation where the lower bound already clears it).

    Returns
    -------
    array, shape (N,), mm (negative: penetration by up to the radius).
    """
    lp, lq = box.to_local(p), box.to_local(q)
    h = box.half_mm
    lo, hi = np.minimum(lp, lq), np.maximum(lp, lq)
    slab = np.maximum(np.maximum(lo - h, -h - hi), 0.0)
    r = np.asarray(radius, dtype=float)[:, None]
    lower = np.sqrt(np.einsum("snk,snk->sn", slab, slab)) - r
    if threshold is not None:
        gap = lower.copy()
        s_idx, n_idx = np.nonzero(lower < threshold)
        if s_idx.size:
            exact = segment_box_distance(p[s_idx, n_idx], q[s_idx, n_idx], box)
            gap[s_idx, n_idx] = exact - r[s_idx, 0]
        return gap.min(axis=0)
    ep = np.maximum(np.abs(lp) - h, 0.0)
    eq = np.maximum(np.abs(lq) - h, 0.0)
    upper = (
        np.sqrt(np.minimum(np.einsum("snk,snk->sn", ep, ep), np.einsum("snk,snk->sn", eq, eq))) - r
    )
    best = upper.min(axis=0)  # (N,)
    refine = (lower < best[None, :]) & (upper - lower > _BOUND_TOL_MM)
    gap = upper.copy()
    s_idx, n_idx = np.nonzero(refine)
    if s_idx.size:
        exact = segment_box_distance(p[s_idx, n_idx], q[s_idx, n_idx], box)
        gap[s_idx, n_idx] = exact - r[s_idx, 0]
    return gap.min(axis=0)


def point_box_distance(points: np.ndarray, box: Box) -> np.ndarray:
    """Distance (mm) of points (..., 3) to a solid box; 0 inside. Shape (...,)."""
    outside = np.maximum(np.abs(box.to_local(points)) - box.half_mm, 0.0)
    return np.sqrt(np.einsum("...k,...k->...", outside, outside))


def check_radii(
    radii_mm: Sequence[float] | float | np.ndarray, n_links: int, field: str
) -> np.ndarray:
    """Link radii (mm, ≥ 0), one per link or one for all; shape (n_links,)."""
    try:
        arr = np.asarray(radii_mm, dtype=float)
    except (TypeError, ValueError):
        raise GeometryError("expected numbers (mm)", field) from None
    if arr.ndim == 0:
        arr = np.full(n_links, float(arr))
    if arr.shape != (n_links,):
        raise GeometryError(
            f"expected one radius per link ({n_links}) or one for all, got {arr.size}", field
        )
    bad = np.flatnonzero(~np.isfinite(arr) | (arr < 0))
    if bad.size:
        raise GeometryError(
            f"expected a finite radius ≥ 0 mm, got {arr[bad[0]]}", f"{field}[{int(bad[0])}]"
        )
    return arr
