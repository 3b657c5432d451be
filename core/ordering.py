"""The measuring order: selected poses in the order that minimizes the robot's travel time.

Travel time between two poses is joint-space, every joint moving at once at its speed limit:
``t(a, b) = max_i |q_a,i − q_b,i| / v_i`` (seconds; degrees and degrees per second, mm and mm per
second for a prismatic joint). The order
is a shortest Hamiltonian path (or a tour through the home pose when one is given: home → poses
→ home), solved with Google OR-Tools' routing library — a deterministic first solution
(``PATH_CHEAPEST_ARC``) improved by guided local search within a time limit (Voudouris & Tsang's
GLS, OR-Tools' recommended metaheuristic for TSPs). An open path is the classic TSP with one
extra dummy node at zero cost to every pose.

Moves are checked for collision at interpolated joint readings (straight lines in joint space,
steps of at most ``step_deg`` on every joint) with :func:`core.feasibility.collision_free`:
every possible move before the search when that takes at most :data:`MAX_PRECHECK_STEPS`
readings, otherwise each pose's :data:`NEAREST_MOVES` shortest moves, and after each search the
moves of the order found that were not checked yet. A colliding straight move is replaced by its
shortest detour through other poses over moves not known to collide (Dijkstra over the move
graph, ``scipy.sparse.csgraph``): the solver orders over these detour times (the metric closure),
so an order always exists; the detours are reported as ``via`` poses. When a search's order
uses a move found colliding only then, the order is searched again from the last one with a
quarter of the time limit (up to :data:`REPAIR_ROUNDS` times). A move with no clear detour
(its poses cut off by collisions) is reported in ``colliding_moves``.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from ortools.constraint_solver import pywrapcp, routing_enums_pb2
from scipy.sparse.csgraph import csgraph_from_dense, shortest_path

from core.errors import InputError
from core.feasibility import Cell, collision_free
from core.robot import RobotModel
from core.vocabulary import Outcome

#: Integer costs for the solver: travel seconds × this (0.1 ms resolution).
COST_SCALE = 10_000
#: Default joint speed limit (degrees per second) when none is given.
DEFAULT_JOINT_SPEED_DEG_S = 90.0
#: Largest joint step (degrees) between the interpolated readings of a checked move.
DEFAULT_STEP_DEG = 2.0
#: Times colliding moves are priced up and the order re-solved (from the last order).
REPAIR_ROUNDS = 10
#: Every move is checked before the search when this many interpolated readings suffice.
MAX_PRECHECK_STEPS = 100_000
#: Moves to its nearest poses checked per pose up front when not every move is affordable.
NEAREST_MOVES = 12
#: Move status codes.
_UNKNOWN, _CLEAR, _COLLIDES = -1, 1, 0
#: Added to every move's time inside the route search so that a zero-time move stays an edge.
_TINY_S = 1e-9
#: Re-solve the order when its detours made it this much (fraction) longer than planned.
_REPLAN_SLACK = 0.005
#: Least search time (s) of a repair round.
_MIN_REPAIR_S = 0.05
#: Price of a colliding move, in multiples of the longest collision-free move.
_COLLISION_PRICE = 100.0


class OrderingError(InputError):
    """Ordering inputs are malformed (speeds, home pose, time limit)."""


@dataclass(frozen=True, kw_only=True)
class MeasuringOrder(Outcome):
    """The poses in measuring order.

    order : array (M,), indices into the given poses, in measuring order.
    travel_s : estimated travel time of that order (home → … → home when ``home`` was given).
    given_travel_s : travel time of the poses in the given order (same home rule).
    move_s : array, travel time of each move of the order (M − 1 moves, or M + 1 with a home).
    via : per move, the poses it passes through (a detour around a colliding straight move;
        −1 is the home pose), empty tuples for straight moves.
    colliding_moves : (from, to) pose indices of moves that collide at an interpolated step
        with no clear detour (−1 stands for the home pose); empty when every move is clear or
        no cell was given.
    checked_steps : interpolated readings checked for collision.
    """

    order: np.ndarray
    travel_s: float
    given_travel_s: float
    move_s: np.ndarray
    via: tuple[tuple[int, ...], ...] = ()
    colliding_moves: tuple[tuple[int, int], ...] = ()
    checked_steps: int = 0

    @property
    def improvement(self) -> float:
        """Fraction of the given order's travel time saved (0.25: 25 % shorter)."""
        return 1.0 - self.travel_s / self.given_travel_s if self.given_travel_s > 0 else 0.0


def travel_times(q_deg: np.ndarray, speeds_deg_s: np.ndarray) -> np.ndarray:
    """Pairwise travel times ``max_i |Δq_i| / v_i`` (s), shape (M, M), from (M, n) readings."""
    return np.max(np.abs(q_deg[:, None, :] - q_deg[None, :, :]) / speeds_deg_s, axis=2)


def path_time(times: np.ndarray, path: Sequence[int]) -> float:
    """Sum of ``times`` along consecutive nodes of ``path``."""
    nodes = np.asarray(path, dtype=int)
    return float(times[nodes[:-1], nodes[1:]].sum()) if nodes.size > 1 else 0.0


def _check_speeds(speeds: Sequence[float] | float | None, n: int) -> np.ndarray:
    value = DEFAULT_JOINT_SPEED_DEG_S if speeds is None else speeds
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise OrderingError("expected numbers (degrees per second)", "joint_speed_deg_s") from None
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    if arr.shape != (n,):
        raise OrderingError(
            f"expected one speed per joint ({n}) or one for all, got {arr.size}",
            "joint_speed_deg_s",
        )
    bad = np.flatnonzero(~np.isfinite(arr) | (arr <= 0))
    if bad.size:
        raise OrderingError(
            f"expected a positive finite speed, got {arr[bad[0]]}",
            f"joint_speed_deg_s[{int(bad[0])}]",
        )
    return arr


def _solve(
    costs: np.ndarray,
    time_limit_s: float,
    solution_limit: int | None,
    start: list[int] | None = None,
) -> list[int]:
    """A tour from node 0 back to node 0 through every node (OR-Tools routing, one vehicle).

    ``start``: a previous tour (node 0 … node 0) to improve from instead of a first solution.
    """
    n = costs.shape[0]
    if n <= 2:
        return list(range(n)) + [0]
    manager = pywrapcp.RoutingIndexManager(n, 1, 0)
    routing = pywrapcp.RoutingModel(manager)
    matrix = np.rint(costs * COST_SCALE).astype(np.int64).tolist()
    transit = routing.RegisterTransitMatrix(matrix)
    routing.SetArcCostEvaluatorOfAllVehicles(transit)
    params = pywrapcp.DefaultRoutingSearchParameters()
    params.first_solution_strategy = routing_enums_pb2.FirstSolutionStrategy.PATH_CHEAPEST_ARC
    params.local_search_metaheuristic = (
        routing_enums_pb2.LocalSearchMetaheuristic.GUIDED_LOCAL_SEARCH
    )
    params.time_limit.FromMilliseconds(max(1, round(1000 * time_limit_s)))
    if solution_limit is not None:
        params.solution_limit = solution_limit
    if start is None:
        solution = routing.SolveWithParameters(params)
    else:
        routing.CloseModelWithParameters(params)
        initial = routing.ReadAssignmentFromRoutes([start[1:-1]], True)
        solution = routing.SolveFromAssignmentWithParameters(initial, params)
    if solution is None:  # cannot happen for a complete graph; a defect if it does
        raise RuntimeError(f"OR-Tools found no tour (status {routing.status()})")
    tour = []
    index = routing.Start(0)
    while not routing.IsEnd(index):
        tour.append(manager.IndexToNode(index))
        index = solution.Value(routing.NextVar(index))
    return tour + [0]


def _moves_clear(
    model: RobotModel, cell: Cell, starts: np.ndarray, ends: np.ndarray, step_deg: float
) -> tuple[np.ndarray, int]:
    """Whether each straight joint-space move (K, n) → (K, n) is collision-free at every step."""
    steps = np.maximum(1, np.ceil(np.max(np.abs(ends - starts), axis=1) / step_deg)).astype(int)
    move = np.repeat(np.arange(starts.shape[0]), steps + 1)
    offset = np.concatenate([np.arange(s + 1) / s for s in steps])  # 0 … 1 per move
    q = starts[move] + offset[:, None] * (ends[move] - starts[move])
    ok = collision_free(model, q, cell)
    return np.logical_and.reduceat(ok, np.r_[0, np.cumsum(steps + 1)[:-1]]), int(q.shape[0])


def _learn(
    model: RobotModel | None,
    cell: Cell | None,
    full: np.ndarray,
    step_deg: float,
    moves: Sequence[tuple[int, int]],
    status: np.ndarray,
) -> int:
    """Check the moves (pose index pairs) whose status is unknown; readings checked."""
    if model is None or cell is None:
        return 0
    fresh = sorted({(min(a, b), max(a, b)) for a, b in moves if status[a, b] == _UNKNOWN})
    if not fresh:
        return 0
    src = np.array([a for a, _ in fresh])
    dst = np.array([b for _, b in fresh])
    clear, n_steps = _moves_clear(model, cell, full[src], full[dst], step_deg)
    flag = np.where(clear, _CLEAR, _COLLIDES).astype(np.int8)
    status[src, dst] = flag
    status[dst, src] = flag
    return n_steps


def _detours(times: np.ndarray, status: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least travel time between poses over moves not known to collide (Dijkstra), and the
    predecessors of each shortest route; a colliding straight move is replaced by its detour
    through other poses, inf when there is none."""
    weights = np.where(status == _COLLIDES, np.inf, times + _TINY_S)
    np.fill_diagonal(weights, np.inf)
    graph = csgraph_from_dense(weights, null_value=np.inf)
    dist, pred = shortest_path(graph, method="D", directed=False, return_predecessors=True)
    return np.where(np.isfinite(dist), dist - _TINY_S, dist), pred


def _chain(pred: np.ndarray, a: int, b: int) -> list[int]:
    """The poses of the shortest route a → b (a direct move when there is none)."""
    out = [b]
    while out[-1] != a and pred[a, out[-1]] >= 0:
        out.append(int(pred[a, out[-1]]))
    return out[::-1] if out[-1] == a else [a, b]


def order_poses(
    q_deg: np.ndarray,
    joint_speed_deg_s: Sequence[float] | float | None = None,
    home_deg: Sequence[float] | None = None,
    time_limit_s: float = 1.0,
    model: RobotModel | None = None,
    cell: Cell | None = None,
    step_deg: float = DEFAULT_STEP_DEG,
    solution_limit: int | None = None,
) -> MeasuringOrder:
    """Order poses (M, n) for the least joint-space travel time (module docstring).

    Parameters
    ----------
    q_deg : array, shape (M, n), joint readings in degrees, in the given (e.g. selection) order.
    joint_speed_deg_s : speed limit per joint (or one for all), degrees per second (mm per
        second for a prismatic joint).
    home_deg : optional home pose (n,), degrees: the order starts and ends there.
    time_limit_s : wall-clock budget of the OR-Tools search, seconds (> 0); each repair round
        after a colliding move gets a quarter of it.
    model, cell : when both are given, every move is checked for collision (module docstring).
    step_deg : largest joint step between checked readings of a move, degrees (> 0).
    solution_limit : stop each search after this many solutions (reproducible runs).
    """
    start = time.perf_counter()
    q = np.asarray(q_deg, dtype=float)
    if q.ndim != 2 or q.shape[0] == 0 or not np.all(np.isfinite(q)):
        raise OrderingError(f"expected finite readings, shape (M ≥ 1, n), got {q.shape}", "q")
    m, n = q.shape
    speeds = _check_speeds(joint_speed_deg_s, n)
    if not (isinstance(time_limit_s, int | float) and 0 < time_limit_s < float("inf")):
        raise OrderingError(f"expected a positive number, got {time_limit_s!r}", "time_limit_s")
    if not (isinstance(step_deg, int | float) and step_deg > 0):
        raise OrderingError(f"expected a positive number, got {step_deg!r}", "step_deg")
    home = None
    if home_deg is not None:
        home = np.asarray(home_deg, dtype=float)
        if home.shape != (n,) or not np.all(np.isfinite(home)):
            raise OrderingError(f"expected {n} finite joint readings (degrees)", "home")
    # "Real" nodes are the robot's poses: [home,] q_1 … q_M. Solver nodes add a dummy node 0
    # at zero cost to every pose when there is no home (an open path).
    full = q if home is None else np.vstack([home, q])
    off = 0 if home is None else 1  # real index of pose k is k + off
    shift = 1 if home is None else 0  # solver node of real index r is r + shift
    times = travel_times(full, speeds)
    r_count = full.shape[0]
    status = np.full((r_count, r_count), _UNKNOWN, dtype=np.int8)
    np.fill_diagonal(status, _CLEAR)
    checked = rounds = 0
    checking = model is not None and cell is not None
    if checking:
        i, j = np.triu_indices(r_count, k=1)
        steps = np.ceil(np.max(np.abs(full[i] - full[j]), axis=1) / step_deg)
        if float(np.sum(steps + 1)) > MAX_PRECHECK_STEPS:
            near = np.argsort(times + np.diag(np.full(r_count, np.inf)), axis=1)[:, :NEAREST_MOVES]
            pairs = sorted({(min(a, b), max(a, b)) for a in range(r_count) for b in near[a]})
            i, j = (np.array(v, dtype=int) for v in zip(*pairs, strict=True))
        checked += _learn(model, cell, full, step_deg, list(zip(i, j, strict=True)), status)
    tour: list[int] | None = None
    while True:
        dist, pred = _detours(times, status)
        price = _COLLISION_PRICE * max(float(times.max()), 1.0 / COST_SCALE)
        costs = np.zeros((r_count + shift, r_count + shift))
        costs[shift:, shift:] = np.where(np.isfinite(dist), dist, price)
        # Later rounds start from the last tour with a quarter of the budget.
        limit = time_limit_s if tour is None else max(time_limit_s / 4, _MIN_REPAIR_S)
        tour = _solve(costs, limit, solution_limit, tour)
        path = [node - shift for node in (tour if home is not None else tour[1:-1])]
        planned = path_time(costs[shift:, shift:], path)
        # Keep the order; re-route its moves until every step of them is known clear. Each pass
        # learns at least one move, so this ends; a colliding move left in a route when nothing
        # new was learned has no detour (the route search never picks a known colliding move).
        while True:
            chains = [_chain(pred, x, y) for x, y in zip(path[:-1], path[1:], strict=True)]
            if not checking:
                break
            moves = [(c[k], c[k + 1]) for c in chains for k in range(len(c) - 1)]
            new = _learn(model, cell, full, step_deg, moves, status)
            checked += new
            if not new or not any(status[x, y] == _COLLIDES for x, y in moves):
                break
            dist, pred = _detours(times, status)
        actual = sum(path_time(times, c) for c in chains)
        if not checking or rounds == REPAIR_ROUNDS or actual <= planned * (1 + _REPLAN_SLACK):
            break
        rounds += 1
    order = np.array([r - off for r in path if r >= off], dtype=int)
    move_s = np.array([path_time(times, c) for c in chains])
    colliding = sorted(
        {
            (a - off, b - off)
            for c in chains
            for a, b in zip(c[:-1], c[1:], strict=False)
            if status[a, b] == _COLLIDES
        }
    )
    via = tuple(tuple(r - off for r in c[1:-1]) for c in chains)
    warnings = []
    if colliding:
        warnings.append(
            f"{len(colliding)} move(s) of the order collide at an interpolated step and no "
            "collision-free detour through the other poses was found; teach a via pose there"
        )
    n_via = sum(1 for v in via if v)
    if n_via:
        warnings.append(
            f"{n_via} move(s) pass through other poses (see via) because the straight move collides"
        )
    travel = float(move_s.sum())
    given_path = list(range(r_count)) + [0] if home is not None else list(range(r_count))
    return MeasuringOrder(
        order=order,
        travel_s=travel,
        given_travel_s=path_time(times, given_path),
        move_s=move_s,
        via=via,
        colliding_moves=tuple(colliding),
        checked_steps=checked,
        status="time_limit" if solution_limit is None else "iteration_limit",
        message=f"{m} poses ordered: {travel:.2f} s of travel",
        iterations=rounds + 1,
        elapsed_s=time.perf_counter() - start,
        warnings=tuple(warnings),
    )
