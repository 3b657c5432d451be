"""Certified relaxation bounds: valid against exhaustive optima, at any point, for I and D."""

from __future__ import annotations

import numpy as np
import pytest

from core.errors import SelectionError
from core.i_bound import _Relaxed, relaxation_bound
from core.i_optimal import select_i
from tests.core.taskspace_cases import exhaustive, exhaustive_logdet, tiny_case


@pytest.mark.parametrize("prior", [False, True])
@pytest.mark.parametrize("count", [3, 4, 5])
@pytest.mark.parametrize("method", ["conic", "first_order"])
def test_i_bound_below_the_exhaustive_optimum_below_the_selection(prior, count, method):
    case = tiny_case(seed=3, prior=prior)
    best, _ = exhaustive(case, count)
    b = relaxation_bound(case.U, count, W=case.W, prior=case.X0, method=method)
    sel = select_i(case.U, case.W, count, prior=case.X0, seed=0, z=b.z)
    assert b.bound <= best * (1 + 1e-12) <= sel.variance_mm2 * (1 + 1e-9)
    assert b.bound <= b.relaxed * (1 + 1e-12)
    assert b.status == "converged" and b.method == method
    assert b.rms_lower_mm == pytest.approx(np.sqrt(b.bound))
    assert abs(b.z.sum() - count) < 1e-6 and b.z.min() >= 0 and b.z.max() <= 1


def test_certificate_is_valid_at_any_point_and_below_the_conic_optimum():
    """(B1) at random feasible z (far from optimal) still bounds every selection, and the
    first-order certificate never exceeds the conic solver's optimum."""
    case = tiny_case(seed=8, prior=True)
    count = 4
    best, _ = exhaustive(case, count)
    conic = relaxation_bound(case.U, count, W=case.W, prior=case.X0, method="conic")
    first = relaxation_bound(case.U, count, W=case.W, prior=case.X0, method="first_order")
    assert first.bound <= conic.relaxed * (1 + 1e-9)
    assert conic.bound <= conic.relaxed * (1 + 1e-12)
    assert first.bound == pytest.approx(conic.relaxed, rel=2e-3)  # both near the optimum
    rel = _Relaxed(case.U, case.W, case.X0, count, np.zeros(0, dtype=int), "I")
    rng = np.random.default_rng(0)
    for _ in range(20):
        z = rng.dirichlet(np.ones(case.U.shape[0])) * count
        z = np.minimum(z, 1.0)
        phi, s, extra = rel.evaluate(z)
        lower = rel.certify(phi, s, extra)
        assert 0 < lower <= best * (1 + 1e-12)
        assert lower >= 2 * phi - (extra + np.sort(s)[-count:].sum()) - 1e-15  # ≥ Frank–Wolfe


@pytest.mark.parametrize("prior", [False, True])
@pytest.mark.parametrize("method", ["conic", "first_order"])
def test_d_bound_with_prior_above_every_selection(prior, method):
    case = tiny_case(seed=4, prior=prior)
    for count in (3, 5):
        b = relaxation_bound(case.U, count, criterion="D", prior=case.X0, method=method)
        assert b.bound >= exhaustive_logdet(case, count) - 1e-9
        assert b.bound >= b.relaxed - 1e-9


def test_bound_with_required_poses_and_monotone_in_count():
    case = tiny_case(seed=3)
    req = np.array([1, 6])
    best, _ = exhaustive(case, 4, required=(1, 6))
    b = relaxation_bound(case.U, 4, W=case.W, required=req)
    assert b.bound <= best * (1 + 1e-12)
    assert np.all(b.z[req] == 1)
    bounds = [relaxation_bound(case.U, m, W=case.W).bound for m in (3, 4, 5, 6)]
    assert all(a >= b * (1 - 1e-3) for a, b in zip(bounds, bounds[1:], strict=False))


def test_target_ends_the_solve_early_with_a_decided_bound():
    case = tiny_case(seed=3)
    full = relaxation_bound(case.U, 4, W=case.W, method="first_order")
    above = relaxation_bound(case.U, 4, W=case.W, method="first_order", target=full.bound * 0.5)
    assert above.bound > full.bound * 0.5  # certified: no selection reaches half the optimum
    assert above.iterations <= full.iterations


def test_bad_inputs_name_the_field():
    case = tiny_case()
    with pytest.raises(SelectionError) as err:
        relaxation_bound(case.U, 4)  # I without W
    assert err.value.field == "work"
    with pytest.raises(SelectionError) as err:
        relaxation_bound(case.U, 40, W=case.W)
    assert err.value.field == "count"
    with pytest.raises(SelectionError) as err:
        relaxation_bound(case.U, 4, W=case.W, criterion="G")
    assert err.value.field == "criterion"
