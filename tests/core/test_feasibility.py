"""Measurability checks on hand-computed geometry: a planar arm, a tracker, boxes, a jig."""

from __future__ import annotations

import math

import numpy as np
import pytest

from core.feasibility import REASONS, Cell, check_poses, collision_free
from core.geometry import Box, GeometryError
from core.instrument import Jig, Tracker
from core.robot import Joint, RobotModel, load_example


def planar() -> RobotModel:
    """Three z-axis joints, links 500, 400, 100 mm along x: at q = 0 the TCP is (1000, 0, 0)."""
    return RobotModel(
        name="planar",
        convention="dh_hayati",
        joints=(
            Joint(a=500.0, min=-170, max=170),
            Joint(a=400.0, min=-180, max=180),
            Joint(a=100.0, min=-180, max=180),
        ),
    )


def test_reflector_behind_a_link_is_rejected_for_line_of_sight() -> None:
    # Beam from the TCP (1000, 0, 0) to (-2000, 0, 600): z = (1000 - x) / 5, so the end of link 2
    # at x = 900 is 100 / sqrt(26) = 19.6 mm from it. Radius 15: clear; radius 25: blocked.
    tracker = Tracker(
        position_mm=(-2000.0, 0.0, 600.0),
        reflector_axis=(-1.0, 0.0, 0.0),  # 11.3° from the beam: facing
        half_angle_deg=30.0,
    )
    q = np.zeros((1, 3))
    clear = check_poses(planar(), q, Cell(link_radii_mm=15.0, instrument=tracker))
    blocked = check_poses(planar(), q, Cell(link_radii_mm=25.0, instrument=tracker))
    assert clear.feasible.tolist() == [True]
    assert blocked.reason.tolist() == ["line_of_sight"]
    assert blocked.counts["line_of_sight"] == 1
    assert blocked.facing_deg[0] == pytest.approx(math.degrees(math.atan(1 / 5)))
    assert blocked.distance_mm[0] == pytest.approx(math.hypot(3000.0, 600.0))


def test_an_obstacle_box_blocks_the_beam() -> None:
    tracker = Tracker(position_mm=(3000.0, 0.0, 0.0), reflector_axis=(1.0, 0.0, 0.0))
    wall = Box(min_mm=(2000, -50, -50), max_mm=(2010, 50, 50), name="wall")
    res = check_poses(planar(), np.zeros((1, 3)), Cell(obstacles=(wall,), instrument=tracker))
    assert res.reason.tolist() == ["line_of_sight"]


def test_reflector_facing_away_beyond_the_half_angle_is_rejected() -> None:
    # Beam along +x; the opening axis turned 25° and 35° about z (the tool frame is the base
    # frame at q = 0); half-angle 30°.
    def tracker(angle_deg: float) -> Tracker:
        a = math.radians(angle_deg)
        return Tracker(position_mm=(3000.0, 0.0, 0.0), reflector_axis=(math.cos(a), math.sin(a), 0))

    q = np.zeros((1, 3))
    ok = check_poses(planar(), q, Cell(instrument=tracker(25.0)))
    away = check_poses(planar(), q, Cell(instrument=tracker(35.0)))
    assert ok.feasible.tolist() == [True]
    assert away.reason.tolist() == ["facing"]
    assert away.facing_deg[0] == pytest.approx(35.0)
    behind = check_poses(planar(), q, Cell(instrument=tracker(180.0)))
    assert behind.reason.tolist() == ["facing"]


def test_range() -> None:
    tracker = Tracker(
        position_mm=(3000.0, 0.0, 0.0), range_mm=(2500, 4000), reflector_axis=(1, 0, 0)
    )
    # q = 0: 2000 mm away (too near); q1 = 180° is out of the limits (±170) and named so first.
    q = np.array([[0.0, 0.0, 0.0], [180.0, 0.0, 0.0], [0.0, 0.0, 90.0]])
    res = check_poses(planar(), q, Cell(instrument=tracker))
    assert res.reason[:2].tolist() == ["range", "joint_limits"]
    # q3 = 90°: TCP at (900, 100, 0), axis along +y: 2102 mm, out of range before facing.
    assert res.reason[2] == "range"


def test_a_pose_penetrating_a_box_obstacle_is_rejected_and_clearance_counts() -> None:
    # q1 = 90°: link 2 runs along +y from (0, 500) to (0, 900), radius 10 mm.
    fixture = Box(min_mm=(-20, 650, -20), max_mm=(20, 750, 20), name="fixture")
    q = np.array([[0.0, 0.0, 0.0], [90.0, 0.0, 0.0]])
    res = check_poses(planar(), q, Cell(link_radii_mm=10.0, obstacles=(fixture,)))
    assert res.reason.tolist() == ["", "obstacle"]
    assert res.counts == {r: int(r == "obstacle") for r in REASONS}
    # A box 60 mm beside link 2: gap 60 − 10 = 50 mm; clearance 40 passes, 60 fails.
    side = Box(min_mm=(60, 600, -20), max_mm=(100, 700, 20))
    one = q[1:]
    assert check_poses(planar(), one, Cell(10.0, (side,), 40.0)).feasible.tolist() == [True]
    res = check_poses(planar(), one, Cell(10.0, (side,), 60.0))
    assert res.reason.tolist() == ["obstacle"]
    assert res.obstacle_clearance_mm[0] == pytest.approx(50.0)


def test_self_collision_of_non_adjacent_links() -> None:
    # q2 = 180°: link 2 folds back over link 1 (adjacent, not tested) and link 3 runs from
    # (100, 0) to (0, 0), on top of link 1: a self-collision. q = (0, 90, 90): 400 mm apart.
    q = np.array([[0.0, 180.0, 0.0], [0.0, 90.0, 90.0]])
    res = check_poses(planar(), q, Cell(link_radii_mm=20.0))
    assert res.reason.tolist() == ["self_collision", ""]
    assert res.self_clearance_mm[1] == pytest.approx(400.0 - 40.0)
    assert collision_free(planar(), q, Cell(link_radii_mm=20.0)).tolist() == [False, True]


def test_first_failing_reason_wins() -> None:
    # Facing away and inside a box: named "facing" (earlier in REASONS).
    tracker = Tracker(position_mm=(3000.0, 0.0, 0.0), reflector_axis=(-1.0, 0.0, 0.0))
    fixture = Box(min_mm=(-20, 650, -20), max_mm=(20, 750, 20))
    q = np.array([[90.0, 0.0, 0.0]])
    res = check_poses(planar(), q, Cell(10.0, (fixture,), instrument=tracker))
    assert res.reason.tolist() == ["facing"]


def test_jig_box() -> None:
    jig = Jig(box_min_mm=(950, -10, -10), box_max_mm=(1050, 10, 10), measures=("x",))
    q = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 90.0]])
    assert check_poses(planar(), q, Cell(instrument=jig)).reason.tolist() == ["", "range"]


def test_touching_pairs_at_the_reference_pose_are_exempt_and_reported() -> None:
    seed = load_example("seed")
    res = check_poses(seed, np.zeros((1, 6)), Cell(link_radii_mm=[80, 60, 50, 45, 45, 40]))
    assert res.feasible.tolist() == [True]
    assert res.exempt_pairs  # the 60 mm wrist offset: links 4 and 6 overlap at any pose
    assert any("not tested" in w for w in res.warnings)


def test_vectorized_equals_one_by_one() -> None:
    seed = load_example("seed")
    rng = np.random.default_rng(5)
    q = rng.uniform(-150, 150, size=(300, 6))
    cell = Cell(
        link_radii_mm=[80, 60, 50, 45, 45, 40],
        obstacles=(Box(min_mm=(-2000, -2000, -600), max_mm=(2000, 2000, -400), name="floor"),),
        clearance_mm=5.0,
        instrument=Tracker(position_mm=(2500, 0, 300), reflector_axis=(0, 0, 1)),
    )
    res = check_poses(seed, q, cell)
    one = [str(check_poses(seed, q[i : i + 1], cell).reason[0]) for i in range(0, 300, 17)]
    assert one == res.reason[::17].tolist()
    assert sum(res.counts.values()) == int((~res.feasible).sum())
    assert len(set(res.reason.tolist())) >= 3  # the case exercises several reasons
    full = check_poses(seed, q, cell, short_circuit=False)
    assert full.reason.tolist() == res.reason.tolist()
    assert not np.isnan(full.self_clearance_mm).any()
    evaluated = ~np.isnan(res.self_clearance_mm)
    np.testing.assert_allclose(res.self_clearance_mm[evaluated], full.self_clearance_mm[evaluated])


def test_bad_cell_fields() -> None:
    with pytest.raises(GeometryError) as err:
        Cell(clearance_mm=-1)
    assert err.value.field == "clearance_mm"
    with pytest.raises(GeometryError) as err:
        check_poses(planar(), np.zeros((1, 3)), Cell(link_radii_mm=[1, 2]))
    assert err.value.field == "link_radii_mm"


def test_rejected_names_each_failing_pose() -> None:
    fixture = Box(min_mm=(-20, 650, -20), max_mm=(20, 750, 20))
    q = np.array([[0.0, 0.0, 0.0], [90.0, 0.0, 0.0], [0.0, 180.0, 0.0]])
    res = check_poses(planar(), q, Cell(link_radii_mm=10.0, obstacles=(fixture,)))
    assert res.rejected(["a", "b", "c"]) == [("b", "obstacle"), ("c", "self_collision")]
