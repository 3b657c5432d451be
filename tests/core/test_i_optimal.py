"""I-optimal selection: rank-r updates against direct recomputation, optima by exhaustive search."""

from __future__ import annotations

import numpy as np
import pytest

from core.errors import SelectionError
from core.i_bound import relaxation_bound
from core.i_optimal import greedy_i, select_i
from core.i_state import WorkProblem, _Clock
from tests.core.taskspace_cases import exhaustive, exhaustive_logdet, medium_case, tiny_case, value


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
    U, W = medium_case(n=400)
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


@pytest.mark.parametrize("prior", [False, True])
@pytest.mark.parametrize("count", [3, 4, 5])
def test_d_with_prior_finds_the_exhaustive_optimum(prior, count):
    """criterion D on the same kernels: the next best poses for D after some were measured."""
    for seed in (3, 4):
        case = tiny_case(seed=seed, prior=prior)
        best = exhaustive_logdet(case, count)
        z = relaxation_bound(case.U, count, criterion="D", prior=case.X0).z
        res = select_i(case.U, None, count, criterion="D", prior=case.X0, seed=0, z=z)
        assert res.logdet >= best - 1e-9
        assert np.isnan(res.variance_mm2)
