"""Swaps of the task-space selection: exact gains and bounds, 1-exchange local optima."""

from __future__ import annotations

import numpy as np
import pytest

from core.i_exchange import _Outs, _pair_gains, exchange_i
from core.i_state import IState, WorkProblem, _Clock
from tests.core.taskspace_cases import medium_case, tiny_case, value


def test_swap_gains_equal_recomputation_and_bounds_hold():
    U, W = medium_case()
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


@pytest.mark.parametrize("criterion", ["I", "D"])
def test_saturated_designs_swap_exactly(criterion, monkeypatch):
    """M·r = L: removing any pose alone leaves X (nearly) singular; the 2r Woodbury identity
    used then gives the exact gains too (forced here for every out by raising Q_MIN)."""
    import core.i_exchange

    monkeypatch.setattr(core.i_exchange, "Q_MIN", 2.0)
    case = tiny_case(seed=8)
    prob = WorkProblem.of(case.U, case.W if criterion == "I" else None, None, 3, criterion)
    sel = np.array([2, 8, 4])
    state = IState(prob, sel)
    outs = _Outs.of(state, sel)
    assert not outs.ok.any()
    block = np.array([0, 5, 7])
    gains, _ = _pair_gains(state, block, state.add_gains()[block], outs, -np.inf)
    base = prob.value(sel)
    for a, i in enumerate(block):
        for b in range(3):
            swapped = sel.copy()
            swapped[b] = i
            assert gains[a, b] == pytest.approx(
                base - prob.value(swapped), rel=1e-6, abs=1e-9 * abs(base)
            )


def test_d_swap_gains_equal_recomputation():
    case = tiny_case(seed=3, prior=True)
    prob = WorkProblem.of(case.U, None, case.X0, 4, "D")
    sel = np.array([0, 3, 5, 9])
    state = IState(prob, sel)
    outs = _Outs.of(state, sel)
    block = np.array([1, 2, 7, 11])
    gains, upper = _pair_gains(state, block, state.add_gains()[block], outs, -np.inf)
    base = prob.value(sel)
    for a, i in enumerate(block):
        for b in range(4):
            swapped = sel.copy()
            swapped[b] = i
            direct = base - prob.value(swapped)
            assert gains[a, b] == pytest.approx(direct, rel=1e-8, abs=1e-10)
            assert upper[a, b] >= direct - 1e-10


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
