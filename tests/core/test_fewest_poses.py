"""Fewest poses for a target: the count matches exhaustive search, the floor is certified."""

from __future__ import annotations

import math

import numpy as np
import pytest

from core.errors import SelectionError
from core.fewest_poses import fewest_poses
from tests.core.taskspace_cases import exhaustive, tiny_case, value


@pytest.mark.parametrize("prior", [False, True])
def test_count_matches_exhaustive_search(prior):
    case = tiny_case(seed=3, prior=prior)
    optimum = {m: exhaustive(case, m)[0] for m in range(1 if prior else 3, 7)}
    # counts that identify the parameters well (a near-singular X is dominated by δI)
    optimum = {m: v for m, v in optimum.items() if v < 1.0}
    values = sorted(optimum.values(), reverse=True)
    # targets between and at the exhaustive optima of consecutive counts
    targets = [math.sqrt(v) * 1.0000001 for v in values] + [
        math.sqrt(0.5 * (a + b)) for a, b in zip(values, values[1:], strict=False)
    ]
    for tau in targets:
        exact = min(m for m, v in optimum.items() if v <= tau * tau)
        res = fewest_poses(case.U, case.W, tau, prior=case.X0, method="auto", seed=0)
        assert res.count == exact
        assert res.count_lower <= exact
        assert res.variance_mm2 <= tau * tau
        assert res.variance_mm2 == pytest.approx(value(case, res.selected), rel=1e-9)
        if res.certificate is not None:  # the certificate proves count_lower − 1 is too few
            assert res.certificate.bound > tau * tau


def test_unreachable_target_names_the_best_achievable_figure():
    case = tiny_case(seed=3)
    flat = case.U.reshape(-1, case.U.shape[2])
    best = math.sqrt(np.trace(case.W @ np.linalg.inv(flat.T @ flat)))
    with pytest.raises(SelectionError) as err:
        fewest_poses(case.U, case.W, best * 0.9)
    assert err.value.field == "target_rms_mm"
    assert f"{best:.4g} mm" in err.value.message
    res = fewest_poses(case.U, case.W, best * 1.0000001)
    assert res.count <= 12 and res.best_mm2 == pytest.approx(best**2)


@pytest.mark.parametrize("bad", [0, -1.0, float("nan"), float("inf"), "x", True])
def test_bad_targets_are_refused(bad):
    case = tiny_case(seed=3)
    with pytest.raises(SelectionError) as err:
        fewest_poses(case.U, case.W, bad)
    assert err.value.field == "target_rms_mm"


def test_prior_alone_reaching_the_target_needs_no_pose():
    case = tiny_case(seed=3, prior=True)
    X = case.X0 + np.einsum("nri,nrj->ij", case.U[:6], case.U[:6])
    tau = math.sqrt(np.trace(case.W @ np.linalg.inv(X)))
    res = fewest_poses(case.U, case.W, tau * 1.01, prior=X)
    assert res.count == 0 and res.selected.size == 0
