"""ISO 9283: AP and RP equal a hand computation; the test cube is the largest that fits
(exhaustive search on small grids); P1–P5 sit where the standard puts them and are reached."""

import itertools
import math

import numpy as np
import pytest

from core.candidates import generate_candidates
from core.errors import InputError
from core.iso9283 import (
    CORNER_FRACTION,
    _largest_cube,
    iso_test_poses,
    pose_accuracy,
)
from core.kinematics import forward_kinematics, tcp_positions
from core.robot import load_example


def test_pose_accuracy_and_repeatability_equal_a_hand_computation():
    commanded = np.array([[0.0, 0.0, 0.0, 179.0, 0.0, -90.0]])
    attained = np.array(
        [[[1, 0, 0, -179.0, 0.1, -90], [0, 2, 0, 179.5, 0.2, -90], [0, 0, 3, 178.0, 0.3, -90]]]
    )
    # By hand: x̄ = 1/3, ȳ = 2/3, z̄ = 1 → AP_P = sqrt(1/9 + 4/9 + 1) = sqrt(14)/3.
    # l_j = |p_j − p̄| = sqrt(17)/3, sqrt(26)/3, sqrt(41)/3 → l̄ = 1.736138820,
    # S_l = sqrt(Σ (l_j − l̄)² / 2) = 0.381313083 → RP_l = l̄ + 3 S_l = 2.880078069.
    # a: deviations from 179° wrapped: +2, +0.5, −1 → AP_a = 0.5; S_a = 1.5 → RP_a = 4.5.
    # b: 0.1, 0.2, 0.3 → AP_b = 0.2, RP_b = 3 · 0.1; c: all on command → 0.
    res = pose_accuracy(commanded, attained)
    (p,) = res.poses
    assert p.ap_p == pytest.approx(math.sqrt(14) / 3, abs=1e-9)
    assert (p.ap_x, p.ap_y, p.ap_z) == pytest.approx((1 / 3, 2 / 3, 1.0))
    assert p.rp_l == pytest.approx(2.880078069, abs=1e-8)
    assert (p.ap_a, p.ap_b, p.ap_c) == pytest.approx((0.5, 0.2, 0.0), abs=1e-9)
    assert (p.rp_a, p.rp_b, p.rp_c) == pytest.approx((4.5, 0.3, 0.0), abs=1e-9)
    assert p.cycles == 3
    assert res.warnings and "30" in res.warnings[0]


def test_positions_only_give_nan_orientation_figures():
    res = pose_accuracy(np.zeros((2, 3)), np.random.default_rng(0).normal(size=(2, 30, 3)))
    assert len(res.poses) == 2 and res.warnings == ()
    assert math.isnan(res.poses[0].ap_a) and math.isfinite(res.poses[0].rp_l)


@pytest.mark.parametrize(
    ("commanded", "attained", "field"),
    [
        (np.zeros((2, 4)), np.zeros((2, 3, 3)), "commanded"),
        (np.zeros((2, 3)), np.zeros((3, 3, 3)), "attained"),
        (np.zeros((2, 3)), np.zeros((2, 1, 3)), "attained"),
        (np.zeros((1, 3)), np.full((1, 3, 3), np.nan), "attained[0][0][0]"),
    ],
)
def test_bad_inputs_name_the_field(commanded, attained, field):
    with pytest.raises(InputError) as err:
        pose_accuracy(commanded, attained)
    assert err.value.field == field


def test_largest_cube_equals_exhaustive_search():
    rng = np.random.default_rng(1)
    for _ in range(30):
        grid = rng.random((6, 5, 7)) < 0.85
        k, places = _largest_cube(grid)
        best, where = 0, set()
        for s in range(1, 6):
            for i, j, m in itertools.product(range(6), range(5), range(7)):
                if (
                    i + s <= 6
                    and j + s <= 5
                    and m + s <= 7
                    and grid[i : i + s, j : j + s, m : m + s].all()
                ):
                    if s > best:
                        best, where = s, set()
                    if s == best:
                        where.add((i, j, m))
        assert k == best
        assert {tuple(int(v) for v in p) for p in places} == where


@pytest.mark.parametrize("name", ["seed", "ur10"])
def test_test_poses_sit_where_the_standard_puts_them(name):
    model = load_example(name)
    res = iso_test_poses(model, seed=0)
    c1, c2, c7, c8 = res.plane_corners_mm
    lo, e = res.cube_min_mm, res.edge_mm
    assert np.allclose(c1, lo) and np.allclose(c7, lo + e)
    assert np.allclose(c2, lo + [e, 0, 0]) and np.allclose(c8, lo + [0, e, e])
    p = res.frames[:, :3]
    assert np.allclose(p[0], lo + e / 2)  # P1 at the cube's centre
    diagonal = np.linalg.norm(c7 - c1)
    for pi, corner in zip(p[1:], (c1, c2, c7, c8), strict=True):
        assert np.linalg.norm(pi - corner) == pytest.approx(CORNER_FRACTION * diagonal)
        assert np.linalg.norm(pi - p[0]) == pytest.approx((0.5 - CORNER_FRACTION) * diagonal)
    # The poses are coplanar with C1, C2, C7, C8 and reached by the joint readings given.
    normal = np.cross(c2 - c1, c8 - c1)
    assert np.allclose((p - c1) @ normal / np.linalg.norm(normal), 0, atol=1e-9)
    assert res.reachable.all() and res.status == "converged"
    assert np.abs(tcp_positions(model, res.q_deg) - p).max() < 1e-2
    lim = model.joint_limits_deg()
    assert np.all((res.q_deg >= lim[:, 0]) & (res.q_deg <= lim[:, 1]))
    # Every point of the cube has a sampled reachable TCP within one cell (it is inside).
    pts = tcp_positions(model, generate_candidates(model, 2**15, seed=0).q_deg)
    lattice = lo + e * np.array(list(itertools.product(np.linspace(0, 1, 5), repeat=3)))
    gap = np.min(np.linalg.norm(lattice[:, None] - pts[None], axis=2), axis=1)
    cell = e / round(e / (np.ptp(pts, axis=0).max() / 24))
    assert gap.max() < cell * math.sqrt(3)


def test_same_seed_same_poses():
    model = load_example("ur10")
    a, b = iso_test_poses(model, seed=3), iso_test_poses(model, seed=3)
    assert np.array_equal(a.frames, b.frames) and np.array_equal(a.q_deg, b.q_deg)
    assert forward_kinematics(model, a.q_deg).shape == (5, 4, 4)
