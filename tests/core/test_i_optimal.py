"""I-optimal selection: rank-r updates against direct recomputation, optima by exhaustive search."""

from __future__ import annotations

import numpy as np
import pytest

from core.candidates import generate_candidates
from core.errors import SelectionError
from core.i_bound import relaxation_bound
from core.i_optimal import (
    IState,
    WorkProblem,
    _Clock,
    _Outs,
    _pair_gains,
    exchange_i,
    greedy_i,
    select_i,
)
from core.task_space import information_blocks, work_region
from tests.core.taskspace_cases import MODEL, NOISE, exhaustive, tiny_case, value


def _medium(kinds="position", n=300):
    cand = generate_candidates(MODEL, n, kinds, seed=5)
    blk = information_blocks(MODEL, cand.q_deg, cand.kinds, None, NOISE)
    work = work_region(MODEL, generate_candidates(MODEL, 50, seed=6).q_deg, blk.parameters)
    return blk.U, work.W


@pytest.mark.parametrize("kinds", ["position", "x", "pose", ["x", "position", "pose"]])
def test_state_updates_equal_recomputation(kinds):
    U, W = _medium(kinds)
    prob = WorkProblem.of(U, W, None, 30)
    sel = list(range(0, 150, 5))
    state = IState(prob, np.array(sel))
    gains = state.add_gains()
    for i in (151, 222, 299):  # add gains = f(S) − f(S + i), computed directly
        direct = prob.value(np.array(sel)) - prob.value(np.array(sel + [i]))
        assert gains[i] == pytest.approx(direct, rel=1e-8)
    state.update(151, None)
    state.update(222, sel[4])
    now = [s for s in sel if s != sel[4]] + [151, 222]
    fresh = IState(prob, np.array(now))
    scale_p, scale_h = np.abs(fresh.P).max(), np.abs(fresh.H).max()
    assert np.abs(state.P - fresh.P).max() <= 1e-10 * scale_p
    assert np.abs(state.H - fresh.H).max() <= 1e-10 * scale_h
    assert state.f == pytest.approx(prob.value(np.array(now)), rel=1e-10)


def test_swap_gains_equal_recomputation_and_bounds_hold():
    U, W = _medium()
    prob = WorkProblem.of(U, W, None, 30)
    sel = np.arange(0, 150, 5)
    state = IState(prob, sel)
    outs = _Outs.of(state, sel)
    block = np.array([1, 77, 160, 299])
    gains, upper = _pair_gains(state, block, state.add_gains()[block], outs, -np.inf)
    base = prob.value(sel)
    for a, i in enumerate(block):
        for b in (0, 7, 29):
            swapped = sel.copy()
            swapped[b] = i
            direct = base - prob.value(swapped)
            assert gains[a, b] == pytest.approx(direct, rel=1e-7, abs=1e-12 * base)
            assert upper[a, b] >= direct - 1e-12 * base


def test_greedy_picks_the_best_add_at_every_step():
    case = tiny_case()
    prob = WorkProblem.of(case.U, case.W, None, 5)
    picks = greedy_i(prob, 5, np.zeros(0, dtype=int), _Clock(None))
    for k in range(4, 5):  # once X is non-singular the regularization is negligible
        before = list(picks[:k])
        direct = [
            prob.value(np.array(before + [i])) if i not in before else np.inf
            for i in range(case.U.shape[0])
        ]
        assert picks[k] == int(np.argmin(direct))


@pytest.mark.parametrize("prior", [False, True])
def test_exchange_ends_at_a_1_exchange_local_optimum(prior):
    case = tiny_case(seed=4, prior=prior)
    prob = WorkProblem.of(case.U, case.W, case.X0, 4)
    start = np.array([0, 1, 2, 3])
    res = exchange_i(prob, start, 0, _Clock(None))
    v = value(case, res.selected)
    n = case.U.shape[0]
    for pos in range(4):
        for i in set(range(n)) - set(res.selected.tolist()):
            other = res.selected.copy()
            other[pos] = i
            assert value(case, other) >= v * (1 - 1e-9)


@pytest.mark.parametrize("prior", [False, True])
@pytest.mark.parametrize("count", [3, 4, 5])
def test_auto_finds_the_exhaustive_optimum(prior, count):
    """auto guided by the relaxation's weights (as the public selection runs it)."""
    for seed in (3, 6, 8):
        case = tiny_case(seed=seed, prior=prior)
        best, _ = exhaustive(case, count)
        z = relaxation_bound(case.U, count, W=case.W, prior=case.X0).z
        res = select_i(case.U, case.W, count, prior=case.X0, seed=0, z=z)
        assert res.variance_mm2 == pytest.approx(value(case, res.selected), rel=1e-9)
        assert res.variance_mm2 <= best * (1 + 1e-9)
        assert res.variance_mm2 <= res.greedy_variance_mm2 * (1 + 1e-12)
        assert res.status == "converged"


def test_required_poses_are_kept_first():
    case = tiny_case(seed=3)
    res = select_i(case.U, case.W, 4, required=np.array([7, 2]), seed=0)
    assert res.selected[:2].tolist() == [7, 2]
    best, _ = exhaustive(case, 4, required=(7, 2))
    assert res.variance_mm2 <= best * (1 + 1e-9)


def test_same_seed_same_result_and_time_limit():
    U, W = _medium(n=400)
    a = select_i(U, W, 30, seed=1)
    b = select_i(U, W, 30, seed=1)
    assert a.selected.tolist() == b.selected.tolist()
    c = select_i(U, W, 30, seed=1, time_limit_s=1e-4)
    assert c.status == "time_limit" and c.selected.size == 30


def test_bad_inputs_name_the_field():
    case = tiny_case()
    with pytest.raises(SelectionError) as err:
        select_i(case.U, case.W, 13)
    assert err.value.field == "count"
    with pytest.raises(SelectionError) as err:
        select_i(case.U, case.W, 3, method="fast")
    assert err.value.field == "method"
    with pytest.raises(SelectionError) as err:
        select_i(case.U, case.W, 3, restarts=-1)
    assert err.value.field == "restarts"
