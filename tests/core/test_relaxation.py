"""Convex relaxation: certificates checked against exhaustive search, solvers against each other."""

from __future__ import annotations

import itertools
import math

import cvxpy as cp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from core.relaxation import (
    FALLBACK_WARNING,
    RelaxationError,
    a_bound,
    d_bound,
    e_bound,
    project_capped_simplex,
    relax_conic,
    relax_d_first_order,
    relaxation,
    round_largest,
    solve_conic,
    whiten,
)


def _blocks(seed: int, n: int = 10, r: int = 3, L: int = 5) -> np.ndarray:
    rng = np.random.default_rng(seed)
    U = rng.standard_normal((n, r, L)) * rng.uniform(0.2, 3.0, (n, 1, 1))
    return U * rng.uniform(0.1, 10.0, L)[None, None, :]  # badly scaled columns


def _exhaustive(U: np.ndarray, count: int, required=()) -> tuple[float, float, float]:
    """Best logdet, best λ_min and best (smallest) tr X⁻¹ over subsets with ``required``."""
    n = U.shape[0]
    free = [i for i in range(n) if i not in set(required)]
    best = (-math.inf, -math.inf, math.inf)
    for rest in itertools.combinations(free, count - len(required)):
        idx = list(required) + list(rest)
        rows = U[idx].reshape(-1, U.shape[2])
        X = rows.T @ rows
        sign, ld = np.linalg.slogdet(X)
        lam = np.linalg.eigvalsh(X)[0]
        tr = float(np.trace(np.linalg.inv(X))) if sign > 0 and lam > 1e-12 else math.inf
        best = (max(best[0], ld if sign > 0 else -math.inf), max(best[1], lam), min(best[2], tr))
    return best


@settings(max_examples=25, deadline=None)
@given(
    seed=st.integers(0, 10_000),
    r=st.sampled_from([1, 3]),
    count=st.integers(3, 5),
    n_req=st.integers(0, 2),
)
def test_bounds_hold_against_exhaustive_search(seed, r, count, n_req):
    L = 3 if r == 1 else 5
    U = _blocks(seed, n=11, r=r, L=L)
    required = list(range(n_req))
    opt_ld, opt_lam, opt_tr = _exhaustive(U, count, required)
    # Bound (1) holds at ANY positive definite X, not only at the relaxation's optimum.
    rng = np.random.default_rng(seed)
    G = rng.standard_normal((L, L))
    assert d_bound(U, G @ G.T + 0.1 * np.eye(L), count, np.array(required)) >= opt_ld - 1e-9
    for criterion in ("D", "E", "A"):
        res = relaxation(U, count, np.array(required), criterion, "conic")
        assert res.logdet_upper >= opt_ld - 1e-9
        assert abs(res.z.sum() - count) < 1e-5 and np.all(res.z[required] == 1.0)
        if criterion == "E":
            assert res.criterion_bound >= opt_lam * (1 - 1e-9)
        if criterion == "A":
            assert res.criterion_bound <= opt_tr * (1 + 1e-9)
    fo = relaxation(U, count, np.array(required), "D", "first_order")
    assert fo.logdet_upper >= opt_ld - 1e-9


def test_first_order_and_conic_agree_and_bound_the_relaxed_optimum():
    U = _blocks(1, n=80, r=3, L=6)
    con = relaxation(U, 12, np.array([0, 1]), "D", "conic")
    fo = relaxation(U, 12, np.array([0, 1]), "D", "first_order")
    assert con.status == "converged" and fo.status == "converged"
    # each bound is ≥ the other's relaxed value (both bound the relaxation's optimum)
    assert fo.logdet_upper >= con.relaxed_logdet - 1e-6
    assert con.logdet_upper >= fo.relaxed_logdet - 1e-6
    assert fo.logdet_upper - fo.relaxed_logdet <= 2e-4 * 6 + 1e-9
    assert abs(fo.logdet_upper - con.logdet_upper) < 5e-3


def test_first_order_bound_is_valid_at_every_stop():
    U = _blocks(2, n=300, r=1, L=4)
    full = relax_d_first_order(whiten(U, 20)[0], 20)
    for limit in (0.0, 1e-3):
        res = relax_d_first_order(whiten(U, 20)[0], 20, time_limit_s=limit)
        assert res.status == "time_limit"
        assert res.logdet_upper >= full.relaxed_logdet - 1e-9
    capped = relax_d_first_order(whiten(U, 20)[0], 20, max_iter=2)
    assert capped.status in ("iteration_limit", "converged")
    assert capped.logdet_upper >= full.relaxed_logdet - 1e-9


def test_bound_is_tight_at_the_conic_optimum():
    U = _blocks(3, n=40, r=3, L=5)
    res = relax_conic(U, 8)
    assert res.logdet_upper - res.relaxed_logdet < 1e-5


@pytest.mark.parametrize("seed", range(5))
def test_projection_onto_capped_simplex_matches_a_qp(seed):
    rng = np.random.default_rng(seed)
    y = rng.normal(0, 1.5, 30)
    total = float(rng.integers(1, 29)) + 0.5
    z = project_capped_simplex(y, total)
    v = cp.Variable(30)
    cp.Problem(cp.Minimize(cp.sum_squares(v - y)), [cp.sum(v) == total, v >= 0, v <= 1]).solve(
        solver=cp.CLARABEL
    )
    assert abs(z.sum() - total) < 1e-9 and z.min() >= 0 and z.max() <= 1
    assert np.sum((z - y) ** 2) <= np.sum((v.value - y) ** 2) + 1e-9
    # KKT: z = clip(y − τ, 0, 1) for one τ
    inner = (z > 0) & (z < 1)
    tau = float(np.mean((y - z)[inner]))
    assert np.allclose((y - z)[inner], tau, atol=1e-12)
    assert np.all(y[z == 0] <= tau + 1e-12) and np.all(y[z == 1] >= 1 + tau - 1e-12)


def test_e_and_a_bounds_from_any_weight_are_valid():
    U = _blocks(4, n=10, r=3, L=4)
    _, opt_lam, opt_tr = _exhaustive(U, 4)
    rng = np.random.default_rng(0)
    for _ in range(10):
        G = rng.standard_normal((4, 4))
        W = G @ G.T
        assert e_bound(U, W, 4, np.zeros(0, int)) >= opt_lam - 1e-9
        assert a_bound(U, W + 0.01 * np.eye(4), 4, np.zeros(0, int)) <= opt_tr + 1e-9


def test_solver_adapter_rejects_unknown_options_and_maps_failures():
    x = cp.Variable()
    with pytest.raises(ValueError, match="'max_iters'"):
        solve_conic(cp.Problem(cp.Minimize(x), [x >= 1]), options={"max_iters": 5})
    with pytest.raises(RelaxationError, match="infeasible"):
        solve_conic(cp.Problem(cp.Minimize(x), [x >= 1, x <= 0]))
    solve = solve_conic(cp.Problem(cp.Minimize(x), [x >= 1]))
    assert solve.status == "converged" and solve.warnings == ()


def test_singular_candidates_raise_a_relaxation_error():
    U = np.zeros((6, 1, 3))
    U[:, 0, 0] = 1.0
    with pytest.raises(RelaxationError, match="identify"):
        relaxation(U, 3, np.zeros(0, int), "D", "first_order")


def test_round_largest_keeps_required_first():
    z = np.array([0.1, 0.9, 0.2, 0.8, 1.0])
    assert round_largest(z, 3, np.array([0])).tolist() == [0, 4, 1]


# ============================================================== scaling, fallback, vocabulary
def _badly_scaled(seed: int, n: int = 50, r: int = 3, L: int = 6) -> np.ndarray:
    """Random blocks with columns scaled by 1e-3 … 1e3 (condition of Σ A_i ≥ 1e6)."""
    U = np.random.default_rng(seed).standard_normal((n, r, L))
    return U * np.logspace(-3, 3, L)[None, None, :]


@pytest.mark.parametrize("seed", range(3))
def test_conic_on_badly_scaled_blocks_matches_the_first_order_bound(seed):
    U = _badly_scaled(seed)
    flat = U.reshape(-1, U.shape[2])
    assert np.linalg.cond(flat.T @ flat) >= 1e6
    required = np.array([0, 1])
    fo = relaxation(U, 10, required, "D", "first_order")
    for con in (relaxation(U, 10, required, "D", "conic"), relax_conic(U, 10, required)):
        assert con.method == "conic" and con.status == "converged" and con.accurate
        assert abs(con.logdet_upper - fo.logdet_upper) <= 1e-3
        assert con.logdet_upper >= con.relaxed_logdet - 1e-9
    assert fo.method == "first_order" and fo.status == "converged"


def test_bounds_on_badly_scaled_blocks_hold_against_exhaustive_search():
    U = _badly_scaled(7, n=10, r=2, L=4)
    opt_ld, opt_lam, opt_tr = _exhaustive(U, 4, [3])
    for criterion in ("D", "E", "A"):
        res = relaxation(U, 4, np.array([3]), criterion, "conic")
        assert res.logdet_upper >= opt_ld - 1e-9
        if criterion == "E":
            assert res.criterion_bound >= opt_lam * (1 - 1e-9)
        if criterion == "A":
            assert res.criterion_bound <= opt_tr * (1 + 1e-9)


def test_a_conic_solve_that_is_not_optimal_falls_back_to_the_first_order_method(monkeypatch):
    import core.relaxation.conic as conic

    real = conic.solve_conic

    def inaccurate(problem, time_limit_s=None, options=None):
        solve = real(problem, time_limit_s, {"max_iter": 3})  # stopped early: not optimal
        assert not solve.optimal and solve.status == "iteration_limit"
        return solve

    monkeypatch.setattr(conic, "solve_conic", inaccurate)
    U = _blocks(5, n=40, r=3, L=5)
    res = relaxation(U, 8, np.zeros(0, int), "D", "conic")
    fo = relaxation(U, 8, np.zeros(0, int), "D", "first_order")
    assert FALLBACK_WARNING in res.warnings
    assert res.status == "converged"
    assert abs(res.logdet_upper - fo.logdet_upper) <= 1e-3


def test_status_table_covers_every_cvxpy_status_and_words_are_the_vocabulary():
    from core.relaxation import STATUS_MAP
    from core.vocabulary import STATUSES

    for name in (
        cp.OPTIMAL,
        cp.OPTIMAL_INACCURATE,
        cp.USER_LIMIT,
        cp.INFEASIBLE,
        cp.INFEASIBLE_INACCURATE,
        cp.UNBOUNDED,
        cp.UNBOUNDED_INACCURATE,
        cp.SOLVER_ERROR,
    ):
        ours, optimal, note = STATUS_MAP[name]
        assert ours is None or ours in STATUSES
        assert optimal == (name == cp.OPTIMAL) and (optimal or note)


def test_first_order_work_is_fixed_by_iterations_not_the_clock():
    U = whiten(_blocks(6, n=400, r=1, L=4), 20)[0]
    a = relax_d_first_order(U, 20)
    b = relax_d_first_order(U, 20)
    assert a.iterations == b.iterations and a.logdet_upper == b.logdet_upper
    assert np.array_equal(a.z, b.z)
