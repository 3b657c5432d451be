"""Continuous refinement: gradient against finite differences, bounds kept, never worse."""

from __future__ import annotations

import numpy as np
import pytest

from core.candidates import generate_candidates
from core.errors import SelectionError
from core.i_optimal import select_i
from core.refine import _Objective, refine_poses
from core.task_space import information_blocks, work_region
from tests.core.taskspace_cases import MODEL, NOISE

CAND = generate_candidates(MODEL, 200, "position", seed=5)
BLK = information_blocks(MODEL, CAND.q_deg, CAND.kinds, None, NOISE)
WORK = work_region(MODEL, generate_candidates(MODEL, 40, seed=6).q_deg, BLK.parameters)


def test_gradient_matches_finite_differences():
    q = CAND.q_deg[:12]
    L = len(BLK.parameters)
    obj = _Objective(MODEL, CAND.kinds[:12], BLK.parameters, NOISE, WORK.W, np.zeros((L, L)))
    x = q.ravel()
    f, g = obj.value_grad(x)
    assert f == pytest.approx(obj.value(x), rel=1e-12)
    rng = np.random.default_rng(0)
    for k in rng.choice(x.size, 6, replace=False):
        h = 1e-3
        e = np.zeros_like(x)
        e[k] = h
        fd = (obj.value(x + e) - obj.value(x - e)) / (2 * h)
        assert g[k] == pytest.approx(fd, rel=1e-4, abs=1e-8 * abs(f))


def test_refinement_lowers_the_criterion_within_limits_and_step():
    sel = select_i(BLK.U, WORK.W, 12, method="exchange").selected
    q = CAND.q_deg[sel]
    res = refine_poses(MODEL, q, CAND.kinds[sel], BLK.parameters, NOISE, WORK.W, step_deg=5.0)
    assert res.variance_after_mm2 <= res.variance_before_mm2
    assert res.gain > 0.0
    assert np.all(np.abs(res.q_deg - q) <= 5.0 + 1e-9)
    lim = MODEL.joint_limits_deg()
    assert np.all((res.q_deg >= lim[:, 0] - 1e-9) & (res.q_deg <= lim[:, 1] + 1e-9))
    with pytest.raises(SelectionError) as err:
        refine_poses(MODEL, q, CAND.kinds[sel], BLK.parameters, NOISE, WORK.W, step_deg=0)
    assert err.value.field == "step"
