"""The measuring order against brute-force optima; colliding moves found and avoided."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from core.feasibility import Cell, collision_free
from core.geometry import Box
from core.ordering import OrderingError, order_poses, path_time, travel_times
from core.robot import Joint, RobotModel


def _brute(q: np.ndarray, speeds: np.ndarray, home: np.ndarray | None) -> float:
    t = travel_times(q if home is None else np.vstack([home, q]), speeds)
    best = np.inf
    m = q.shape[0]
    for perm in itertools.permutations(range(m)):
        if home is None:
            best = min(best, path_time(t, perm))
        else:
            best = min(best, path_time(t, [0, *(p + 1 for p in perm), 0]))
    return best


def test_travel_time_is_the_slowest_joint() -> None:
    t = travel_times(np.array([[0.0, 0.0], [90.0, 30.0]]), np.array([90.0, 10.0]))
    assert t[0, 1] == pytest.approx(3.0)  # joint 2: 30° at 10 °/s
    assert t[1, 0] == t[0, 1] and t[0, 0] == 0.0


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
@pytest.mark.parametrize("with_home", [False, True])
def test_order_equals_the_brute_force_optimum(seed: int, with_home: bool) -> None:
    rng = np.random.default_rng(seed)
    m = 7 if with_home else 8
    q = rng.uniform(-170, 170, size=(m, 6))
    speeds = rng.uniform(60, 180, size=6)
    home = np.zeros(6) if with_home else None
    out = order_poses(q, speeds, home, time_limit_s=0.5)
    assert sorted(out.order.tolist()) == list(range(m))
    assert out.travel_s == pytest.approx(_brute(q, speeds, home), abs=1e-3)
    # The reported time is the order's own time, and the given order's time is right.
    t = travel_times(q, speeds)
    if home is None:
        assert out.travel_s == pytest.approx(path_time(t, out.order))
        assert out.given_travel_s == pytest.approx(path_time(t, range(m)))
        assert out.move_s.size == m - 1
    else:
        assert out.move_s.size == m + 1
    assert out.travel_s <= out.given_travel_s + 1e-9


def test_single_pose_and_bad_inputs() -> None:
    out = order_poses(np.zeros((1, 3)), 90.0)
    assert out.order.tolist() == [0] and out.travel_s == 0.0
    with pytest.raises(OrderingError) as err:
        order_poses(np.zeros((3, 3)), [90, 0, 90])
    assert err.value.field == "joint_speed_deg_s[1]"
    with pytest.raises(OrderingError) as err:
        order_poses(np.zeros((3, 3)), 90, home_deg=[0, 0])
    assert err.value.field == "home"
    with pytest.raises(OrderingError) as err:
        order_poses(np.zeros((3, 3)), 90, time_limit_s=0)
    assert err.value.field == "time_limit_s"


def _planar() -> RobotModel:
    return RobotModel(
        name="planar",
        convention="dh_hayati",
        joints=(Joint(a=500.0), Joint(a=400.0), Joint(a=100.0)),
    )


def test_a_colliding_move_is_avoided_or_reported() -> None:
    model = _planar()
    # A post at (1000, 0): sweeping q1 from −60° to 60° with the arm stretched hits it.
    post = Box(min_mm=(960, -20, -50), max_mm=(1040, 20, 50), name="post")
    cell = Cell(link_radii_mm=10.0, obstacles=(post,), reference_q_deg=(-90, 0, 0))
    a, b, c = [-60.0, 0.0, 0.0], [60.0, 0.0, 0.0], [0.0, 150.0, 0.0]
    # The set-up itself, checked at fine steps: A→B collides; A→C and C→B are clear.
    f = np.linspace(0, 1, 601)[:, None]

    def clear(p, r):
        return collision_free(model, np.asarray(p) + f * (np.asarray(r) - np.asarray(p)), cell)

    assert not clear(a, b).all() and clear(a, c).all() and clear(c, b).all()
    # Without the check the shortest path uses A→B (120 + 150 s < 150 + 150 s at 1 °/s).
    q = np.array([a, b, c])
    blind = order_poses(q, 1.0, time_limit_s=0.2)
    assert blind.travel_s == pytest.approx(270.0)
    checked = order_poses(q, 1.0, time_limit_s=0.2, model=model, cell=cell)
    assert checked.colliding_moves == ()
    assert checked.travel_s == pytest.approx(300.0)
    assert checked.order.tolist() in ([0, 2, 1], [1, 2, 0])
    assert checked.via == ((), ())
    assert checked.checked_steps > 0
    # Two poses only: the colliding move has no detour and is reported.
    two = order_poses(q[:2], 1.0, time_limit_s=0.2, model=model, cell=cell)
    assert two.colliding_moves in (((0, 1),), ((1, 0),))
    assert two.warnings
    # With C as the home pose, A → B goes through home: home → A → (home) → B → home.
    home = order_poses(q[:2], 1.0, home_deg=c, time_limit_s=0.2, model=model, cell=cell)
    assert home.colliding_moves == ()
    assert home.via[1] == (-1,)
    assert home.travel_s == pytest.approx(4 * 150.0)
    assert home.move_s.tolist() == pytest.approx([150.0, 300.0, 150.0])
