"""Kernel state of the task-space selection: rank-r updates against direct recomputation."""

from __future__ import annotations

import numpy as np
import pytest

from core.i_state import IState, WorkProblem
from tests.core.taskspace_cases import medium_case


@pytest.mark.parametrize("kinds", ["position", "x", "pose", ["x", "position", "pose"]])
def test_state_updates_equal_recomputation(kinds):
    U, W = medium_case(kinds)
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


def test_d_add_gains_are_logdet_increases():
    U, _ = medium_case()
    prior = np.einsum("nri,nrj->ij", U[200:230], U[200:230])
    prob = WorkProblem.of(U, None, prior, 20, "D")
    sel = np.arange(0, 60, 3)
    gains = IState(prob, sel).add_gains()
    for i in (61, 150):
        assert gains[i] == pytest.approx(prob.value(sel) - prob.value(np.append(sel, i)), rel=1e-9)
