"""Distance kernels against hand-computed geometry and brute-force sampling."""

from __future__ import annotations

import numpy as np
import pytest

from core.geometry import (
    Box,
    GeometryError,
    check_radii,
    least_box_gap,
    point_box_distance,
    segment_box_distance,
    segment_distance,
)

#: Samples along a segment for the brute-force minimum (interior minima err to second order).
_SAMPLES = 1201


def _sampled(p: np.ndarray, q: np.ndarray, n: int = _SAMPLES) -> np.ndarray:
    t = np.linspace(0.0, 1.0, n)[:, None]
    return p + t * (q - p)


def _brute_segments(p1, q1, p2, q2) -> float:
    a, b = _sampled(p1, q1), _sampled(p2, q2)
    diff = a[:, None, :] - b[None, :, :]
    return float(np.sqrt(np.min(np.einsum("ijk,ijk->ij", diff, diff))))


def _brute_box(p, q, box: Box) -> float:
    # Independent: the point-to-box distance written from the box's corners and axes directly.
    pts = _sampled(p, q, 20001)
    rot = box.rotation
    local = (pts - np.asarray(box.frame_mm)) @ rot  # coordinates in the box's own frame
    lo, hi = np.asarray(box.min_mm), np.asarray(box.max_mm)
    out = np.maximum(lo - local, 0.0) + np.maximum(local - hi, 0.0)
    return float(np.min(np.linalg.norm(out, axis=1)))


def test_segment_distance_hand_cases() -> None:
    o = np.zeros(3)
    x, y, z = np.eye(3)
    # Crossing lines 5 mm apart along z.
    assert segment_distance(-x, x, -y + 5 * z, y + 5 * z) == pytest.approx(5.0)
    # Parallel, overlapping: 3 mm apart.
    assert segment_distance(o, 10 * x, 2 * x + 3 * y, 20 * x + 3 * y) == pytest.approx(3.0)
    # Parallel, disjoint along the line: endpoint gap (3, 4) → 5.
    assert segment_distance(o, x, 4 * x + 4 * y, 9 * x + 4 * y) == pytest.approx(5.0)
    # A point against a segment, and two points.
    assert segment_distance(3 * y, 3 * y, -x, x) == pytest.approx(3.0)
    assert segment_distance(o, o, 3 * x + 4 * y, 3 * x + 4 * y) == pytest.approx(5.0)
    # Touching end to end.
    assert segment_distance(o, x, x, x + y) == pytest.approx(0.0)


def test_capsule_distance_equals_brute_force_sampling() -> None:
    rng = np.random.default_rng(7)
    cases = rng.uniform(-150.0, 150.0, size=(120, 4, 3))
    # Near-parallel and degenerate cases too.
    cases[:10, 3] = cases[:10, 2] + (cases[:10, 1] - cases[:10, 0]) * 0.7 + 1e-9
    cases[10:15, 1] = cases[10:15, 0]
    cases[15:20, 3] = cases[15:20, 2]
    radii = rng.uniform(0.0, 40.0, size=(120, 2))
    got = segment_distance(cases[:, 0], cases[:, 1], cases[:, 2], cases[:, 3]) - radii.sum(1)
    want = np.array([_brute_segments(*c) for c in cases]) - radii.sum(1)
    np.testing.assert_allclose(got, want, atol=0.1)
    assert np.all(got <= want + 1e-9)  # sampling can only overestimate the least distance


def test_segment_box_distance_hand_cases() -> None:
    box = Box(min_mm=(0, 0, 0), max_mm=(10, 10, 10))
    # Above the top face, parallel to it: 5 mm.
    assert segment_box_distance(np.array([-5, 5, 15.0]), np.array([15, 5, 15.0]), box) == (
        pytest.approx(5.0)
    )
    # Through the box: 0.
    assert segment_box_distance(np.array([-5, 5, 5.0]), np.array([15, 5, 5.0]), box) == 0.0
    # Past an edge: the edge (10, 10, z) is sqrt(2)·1 from the diagonal line x + y = 22.
    d = segment_box_distance(np.array([12, 10, 5.0]), np.array([10, 12, 5.0]), box)
    assert d == pytest.approx(np.sqrt(2.0))
    # Toward a corner: endpoint (13, 14, 10) → corner (10, 10, 10): 5.
    d = segment_box_distance(np.array([13, 14, 10.0]), np.array([23, 24, 10.0]), box)
    assert d == pytest.approx(5.0)
    # A rotated box: 45° about z, centred on the origin, half-width 10; point on the x axis.
    rot = Box(min_mm=(-10, -10, -10), max_mm=(10, 10, 10), frame_rpy_deg=(0, 0, 45))
    p = np.array([20.0, 0.0, 0.0])
    assert point_box_distance(p, rot) == pytest.approx(20.0 - 10.0 * np.sqrt(2.0))


def test_segment_box_distance_equals_brute_force_sampling() -> None:
    rng = np.random.default_rng(3)
    for k in range(60):
        lo = rng.uniform(-100, 0, 3)
        box = Box(
            min_mm=tuple(lo),
            max_mm=tuple(lo + rng.uniform(5, 120, 3)),
            frame_mm=tuple(rng.uniform(-50, 50, 3)),
            frame_rpy_deg=tuple(rng.uniform(-180, 180, 3)) if k % 2 else (0.0, 0.0, 0.0),
        )
        seg = rng.uniform(-250, 250, size=(2, 3))
        if k % 7 == 0:
            seg[1] = seg[0]  # a point
        got = float(segment_box_distance(seg[0], seg[1], box))
        assert got == pytest.approx(_brute_box(seg[0], seg[1], box), abs=0.1)


def test_kernels_broadcast_over_poses() -> None:
    rng = np.random.default_rng(0)
    p = rng.normal(size=(4, 50, 3)) * 100
    q = rng.normal(size=(4, 50, 3)) * 100
    box = Box(min_mm=(-10, -10, -10), max_mm=(10, 10, 10))
    assert segment_distance(p, q, p[::-1], q[::-1]).shape == (4, 50)
    out = segment_box_distance(p, q, box)
    assert out.shape == (4, 50)
    assert out[1, 7] == pytest.approx(float(segment_box_distance(p[1, 7], q[1, 7], box)))


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"min_mm": (0, 0, 0), "max_mm": (1, 1, 0)}, "obstacles[2].max"),
        ({"min_mm": (0, 0), "max_mm": (1, 1, 1)}, "obstacles[2].min"),
        ({"min_mm": (0, 0, 0), "max_mm": (1, 1, float("nan"))}, "obstacles[2].max"),
        ({"min_mm": (0, 0, 0), "max_mm": (1, 1, 1), "frame_rpy_deg": (0, 0)}, None),
    ],
)
def test_bad_boxes_name_the_field(kwargs, field) -> None:
    with pytest.raises(GeometryError) as err:
        Box(field="obstacles[2]", **kwargs)
    assert err.value.field == (field or "obstacles[2].frame_rpy_deg")


def test_radii() -> None:
    assert check_radii(40, 3, "r").tolist() == [40, 40, 40]
    with pytest.raises(GeometryError) as err:
        check_radii([1, -2, 3], 3, "link_radii_mm")
    assert err.value.field == "link_radii_mm[1]"
    with pytest.raises(GeometryError):
        check_radii([1, 2], 3, "link_radii_mm")


def test_least_box_gap_equals_the_exact_minimum_over_segments() -> None:
    rng = np.random.default_rng(11)
    p = rng.uniform(-400, 400, size=(7, 500, 3))
    q = p + rng.normal(size=(7, 500, 3)) * 150
    radius = rng.uniform(0, 40, 7)
    for box in (
        Box(min_mm=(-2000, -2000, -600), max_mm=(2000, 2000, -400)),
        Box(min_mm=(0, -50, -50), max_mm=(100, 50, 50), frame_rpy_deg=(10, 20, 30)),
    ):
        want = (segment_box_distance(p, q, box) - radius[:, None]).min(axis=0)
        np.testing.assert_allclose(least_box_gap(p, q, radius, box), want, atol=1e-9)
        # As a decision at a threshold: exact below it, at least the threshold above it.
        for threshold in (-5.0, 20.0, 150.0):
            got = least_box_gap(p, q, radius, box, threshold)
            below = want < threshold
            np.testing.assert_allclose(got[below], want[below], atol=1e-9)
            assert np.all(got[~below] >= threshold - 1e-9)
            assert np.all(got <= want + 1e-9)
