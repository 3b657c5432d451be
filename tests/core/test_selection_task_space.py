"""Criterion I and prior information through the selection package's select_blocks/select_poses."""

from __future__ import annotations

import math

import numpy as np
import pytest

from core.candidates import generate_candidates
from core.errors import SelectionError
from core.selection import select_blocks, select_poses
from core.task_space import predicted_rms_mm, prior_information, work_region
from core.task_space_selection import WorkSpec
from tests.core.taskspace_cases import MODEL, NOISE, exhaustive, exhaustive_logdet, tiny_case

CAND = generate_candidates(MODEL, 200, "position", seed=1)
WORK_Q = generate_candidates(MODEL, 30, seed=2).q_deg


@pytest.mark.parametrize("prior", [False, True])
def test_select_blocks_i_bound_optimum_value(prior):
    case = tiny_case(seed=3, prior=prior)
    best, _ = exhaustive(case, 4)
    res = select_blocks(case.U, 4, criterion="I", work=case.W, prior=case.X0)
    assert res.criterion == "I" and res.criterion_value <= best * (1 + 1e-9)
    assert res.bound.criterion_bound <= best * (1 + 1e-12)
    assert res.predicted_rms_mm == pytest.approx(math.sqrt(res.criterion_value))
    assert res.predicted_rms_lower_mm == pytest.approx(math.sqrt(res.bound.criterion_bound))
    # work blocks give the same W
    J = np.random.default_rng(0).normal(size=(5, 3, case.U.shape[2]))
    a = select_blocks(case.U, 4, criterion="I", work=J)
    b = select_blocks(case.U, 4, criterion="I", work=np.einsum("pki,pkj->ij", J, J) / 5)
    assert a.selected.tolist() == b.selected.tolist()


def test_select_blocks_d_with_prior_and_target():
    case = tiny_case(seed=4, prior=True)
    res = select_blocks(case.U, 4, criterion="D", prior=case.X0)
    assert res.logdet >= exhaustive_logdet(case, 4) - 1e-9
    assert res.logdet <= res.bound.logdet_upper + 1e-9 and res.bound.d_efficiency <= 1
    tau = math.sqrt(exhaustive(case, 5)[0]) * 1.0000001
    few = select_blocks(case.U, None, criterion="I", work=case.W, prior=case.X0, target_rms_mm=tau)
    assert few.selected.size == min(m for m in range(1, 8) if exhaustive(case, m)[0] <= tau**2)
    assert few.count_lower <= few.selected.size


def test_select_poses_i_from_work_joint_values_and_measured_poses():
    res = select_poses(
        MODEL,
        CAND.q_deg[10:],
        "position",
        8,
        criterion="I",
        work=WORK_Q,
        noise=NOISE,
        measured_q_deg=CAND.q_deg[:10],
    )
    W = work_region(MODEL, WORK_Q, res.parameters).W
    X = prior_information(MODEL, CAND.q_deg[:10], "position", res.parameters, NOISE)
    X = X + prior_information(
        MODEL, CAND.q_deg[10:][res.selected], "position", res.parameters, NOISE
    )
    assert res.predicted_rms_mm == pytest.approx(predicted_rms_mm(W, X), rel=1e-9)
    spec = select_poses(
        MODEL,
        CAND.q_deg[10:],
        "position",
        8,
        criterion="I",
        work=WorkSpec(q_deg=WORK_Q),
        noise=NOISE,
        measured_q_deg=CAND.q_deg[:10],
    )
    assert spec.selected.tolist() == res.selected.tolist()


def test_errors_name_the_field():
    case = tiny_case(seed=3)
    with pytest.raises(SelectionError) as err:
        select_blocks(case.U, 4, criterion="I")
    assert err.value.field == "work"
    with pytest.raises(SelectionError) as err:
        select_blocks(case.U, 4, criterion="I", work=np.eye(3))
    assert err.value.field == "work"
    with pytest.raises(SelectionError) as err:
        select_blocks(case.U, 4, criterion="E", prior=np.eye(case.U.shape[2]))
    assert err.value.field == "prior"
    with pytest.raises(SelectionError) as err:
        select_blocks(case.U, 4, criterion="D", prior=-np.eye(case.U.shape[2]))
    assert err.value.field == "prior"
    with pytest.raises(SelectionError) as err:
        select_blocks(case.U, 4, criterion="I", work=case.W, target_rms_mm=1.0)
    assert err.value.field == "count"
    with pytest.raises(SelectionError) as err:
        select_blocks(case.U, 4, criterion="I", work=case.W, method="relaxation")
    assert err.value.field == "method"
