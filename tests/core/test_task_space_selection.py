"""The task-space selection from joint values: figures consistent, errors named by field."""

from __future__ import annotations

import math

import numpy as np
import pytest

from core.candidates import generate_candidates
from core.errors import InputError, SelectionError
from core.kinematics import tcp_positions
from core.task_space import predicted_rms_mm, prior_information, work_region
from core.task_space_selection import WorkSpec, select_for_work
from tests.core.taskspace_cases import MODEL, NOISE

CAND = generate_candidates(MODEL, 120, "position", seed=7)
WORK_Q = generate_candidates(MODEL, 30, seed=8).q_deg


def test_figures_are_consistent_and_certified():
    res = select_for_work(MODEL, CAND.q_deg, "position", WorkSpec(q_deg=WORK_Q), NOISE, count=12)
    work = work_region(MODEL, WORK_Q, res.parameters)
    X = prior_information(MODEL, CAND.q_deg[res.selected], "position", res.parameters, NOISE)
    assert res.predicted_rms_mm == pytest.approx(predicted_rms_mm(work.W, X), rel=1e-9)
    assert 0 < res.predicted_rms_lower_mm <= res.predicted_rms_mm
    assert res.efficiency == pytest.approx(res.predicted_rms_lower_mm / res.predicted_rms_mm)
    assert math.isinf(res.prior_rms_mm) and res.count == 12 and res.accuracy is None


def test_prior_target_map_and_refinement():
    measured = CAND.q_deg[:4]
    res = select_for_work(
        MODEL,
        CAND.q_deg[4:],
        "position",
        WorkSpec(q_deg=WORK_Q),
        NOISE,
        count=6,
        measured_q_deg=measured,
        with_accuracy_map=True,
        refine=True,
    )
    assert res.predicted_rms_mm < res.prior_rms_mm
    assert res.accuracy is not None
    assert np.all(res.accuracy.std_after_mm <= res.accuracy.std_before_mm)
    assert np.sqrt(np.mean(res.accuracy.std_after_mm**2)) == pytest.approx(res.predicted_rms_mm)
    assert res.refinement is not None and res.refinement.variance_after_mm2 <= (
        res.predicted_rms_mm**2 * (1 + 1e-9)
    )
    target = res.predicted_rms_mm * 1.2
    few = select_for_work(
        MODEL,
        CAND.q_deg[4:],
        "position",
        WorkSpec(q_deg=WORK_Q),
        NOISE,
        target_rms_mm=target,
        measured_q_deg=measured,
    )
    assert few.predicted_rms_mm <= target
    assert few.count_lower is not None and few.count_lower <= few.count <= 6


def test_box_work_region():
    centre = np.median(tcp_positions(MODEL, CAND.q_deg), axis=0)
    spec = WorkSpec(box_min_mm=centre - 200, box_max_mm=centre + 200, count=20, seed=0)
    res = select_for_work(MODEL, CAND.q_deg, "position", spec, NOISE, count=10)
    assert 0 < res.work_q_deg.shape[0] <= 20


def test_errors_name_the_field():
    spec = WorkSpec(q_deg=WORK_Q)
    with pytest.raises(SelectionError) as err:
        select_for_work(MODEL, CAND.q_deg, "position", spec, None, count=5)
    assert err.value.field == "noise"
    with pytest.raises(SelectionError) as err:
        select_for_work(MODEL, CAND.q_deg, "position", spec, NOISE)
    assert err.value.field == "count"
    with pytest.raises(SelectionError) as err:
        select_for_work(MODEL, CAND.q_deg, "position", spec, NOISE, target_rms_mm=1e-6)
    assert err.value.field == "target_rms_mm" and "cannot be reached" in err.value.message
    bad = WORK_Q.copy()
    bad[2, 4] = 150.0
    with pytest.raises(InputError) as err:
        select_for_work(MODEL, CAND.q_deg, "position", WorkSpec(q_deg=bad), NOISE, count=5)
    assert err.value.field == "work.q[2][4]"
    with pytest.raises(SelectionError) as err:
        select_for_work(MODEL, CAND.q_deg, "position", WorkSpec(), NOISE, count=5)
    assert err.value.field == "work"


def test_next_best_poses_for_d_on_top_of_measured_poses():
    measured = CAND.q_deg[:6]
    res = select_for_work(
        MODEL,
        CAND.q_deg[6:],
        "position",
        WorkSpec(q_deg=WORK_Q),
        NOISE,
        criterion="D",
        count=5,
        measured_q_deg=measured,
    )
    X0 = prior_information(MODEL, measured, "position", res.parameters, NOISE)
    X = X0 + prior_information(
        MODEL, CAND.q_deg[6:][res.selected], "position", res.parameters, NOISE
    )
    assert res.logdet == pytest.approx(np.linalg.slogdet(X)[1], rel=1e-12)
    assert res.logdet <= res.logdet_upper + 1e-9 and 0 < res.d_efficiency <= 1
    assert res.predicted_rms_mm < res.prior_rms_mm  # reported over the work poses too
    assert math.isnan(res.predicted_rms_lower_mm) and res.criterion == "D"
    without = select_for_work(
        MODEL, CAND.q_deg, "position", None, None, criterion="D", count=8, measured_q_deg=measured
    )
    assert math.isnan(without.predicted_rms_mm) and without.work_q_deg is None
