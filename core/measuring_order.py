"""The order to measure poses in: a short joint-space path from the start (home) configuration.

The robot moves its joints simultaneously, so the time from pose a to pose b grows with the
largest joint motion ``d(a, b) = max_i |q_a,i − q_b,i|`` (degrees; Chebyshev distance). The order
is an open travelling-salesman path over the poses, starting at ``start_deg`` (default: every
joint at 0) and ending anywhere: OR-Tools' routing solver (a cheapest-arc start improved by local
search to a local optimum; deterministic), with a zero-cost return to the start so the path is
open. The measured values do not depend on the order; only the cell's time does.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from core.errors import InputError
from core.vocabulary import Outcome, Status

#: Arc costs are integers for the solver: hundredths of a degree.
COST_PER_DEG = 100
#: Above this many poses the order is the cheapest-arc path only: the local search's time grows
#: fast with N (bench/measuring_order.py), and a cell measures tens of poses.
MAX_LOCAL_SEARCH_POSES = 80


@dataclass(frozen=True, kw_only=True)
class MeasuringOrder(Outcome):
    """A measuring order.

    Attributes
    ----------
    order : array (N,) int, positions of the poses in measuring order.
    travel_deg : float, the path's total largest-joint motion from the start, degrees.
    given_travel_deg : float, the same for the poses in the order given.
    """

    order: np.ndarray
    travel_deg: float
    given_travel_deg: float


def joint_travel_deg(q_deg: np.ndarray, start_deg: np.ndarray) -> float:
    """Σ of the largest joint motion along ``start → q_0 → q_1 → …`` (degrees)."""
    path = np.vstack([start_deg[None, :], q_deg])
    return float(np.abs(np.diff(path, axis=0)).max(axis=1).sum())


def measuring_order(q_deg: np.ndarray, start_deg: np.ndarray | None = None) -> MeasuringOrder:
    """A short order to measure the poses ``q_deg`` (array (N, n), degrees) in, from
    ``start_deg`` (array (n,), degrees; default zeros). See the module docstring."""
    from ortools.constraint_solver import pywrapcp, routing_enums_pb2

    t0 = time.perf_counter()
    q = np.asarray(q_deg, dtype=float)
    if q.ndim != 2 or q.shape[0] == 0 or not np.all(np.isfinite(q)):
        raise InputError(f"expected finite joint angles, shape (N, n), got {q.shape}", field="q")
    start = np.zeros(q.shape[1]) if start_deg is None else np.asarray(start_deg, dtype=float)
    if start.shape != (q.shape[1],) or not np.all(np.isfinite(start)):
        raise InputError(f"expected {q.shape[1]} finite angles, got {start.shape}", field="start")
    n = q.shape[0]
    nodes = np.vstack([start[None, :], q])  # node 0: the start
    cost = np.abs(nodes[:, None, :] - nodes[None, :, :]).max(axis=2)
    arcs = np.rint(cost * COST_PER_DEG).astype(np.int64)
    arcs[:, 0] = 0  # the return to the start is free: an open path
    table = arcs.tolist()
    manager = pywrapcp.RoutingIndexManager(n + 1, 1, 0)
    routing = pywrapcp.RoutingModel(manager)
    callback = routing.RegisterTransitCallback(
        lambda i, j: table[manager.IndexToNode(i)][manager.IndexToNode(j)]
    )
    routing.SetArcCostEvaluatorOfAllVehicles(callback)
    params = pywrapcp.DefaultRoutingSearchParameters()
    params.first_solution_strategy = routing_enums_pb2.FirstSolutionStrategy.PATH_CHEAPEST_ARC
    if n > MAX_LOCAL_SEARCH_POSES:
        params.solution_limit = 1  # the cheapest-arc path only
    solution = routing.SolveWithParameters(params)
    status: Status
    if solution is None:  # cannot happen for a complete graph; kept as a stated result
        order = np.arange(n)
        status, message = "failed", "the routing solver found no path; the given order is kept"
    else:
        visits: list[int] = []
        index = solution.Value(routing.NextVar(routing.Start(0)))
        while not routing.IsEnd(index):
            visits.append(manager.IndexToNode(index) - 1)
            index = solution.Value(routing.NextVar(index))
        order = np.array(visits, dtype=int)
        status, message = "converged", "a local optimum of the joint travel"
    given = joint_travel_deg(q, start)
    travel = joint_travel_deg(q[order], start)
    if travel > given:  # never worse than the order given
        order, travel = np.arange(n), given
    return MeasuringOrder(
        order=order,
        travel_deg=travel,
        given_travel_deg=given,
        status=status,
        message=f"{message}: {travel:.0f}° of largest-joint motion ({given:.0f}° as given)",
        elapsed_s=time.perf_counter() - t0,
    )
