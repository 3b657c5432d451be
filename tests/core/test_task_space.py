"""Task space: the work matrix, predictions and the accuracy map against direct formulas."""

from __future__ import annotations

import math

import numpy as np
import pytest

from core.candidates import generate_candidates
from core.errors import InputError
from core.jacobian import error_propagation, pose_jacobian
from core.kinematics import tcp_positions
from core.observability import predicted_rms_mm as observability_rms
from core.robot import load_example
from core.task_space import (
    accuracy_map,
    check_work_q,
    information_blocks,
    nearest_work_poses,
    predicted_rms_mm,
    predicted_variance,
    prior_information,
    tcp_std_mm,
    work_matrix,
    work_poses_in_box,
    work_region,
)
from tests.core.taskspace_cases import MODEL, NOISE, P9

Q = generate_candidates(MODEL, 30, seed=1).q_deg
QW = generate_candidates(MODEL, 25, seed=2).q_deg


def test_work_matrix_is_the_mean_of_jtj():
    J = np.random.default_rng(0).normal(size=(7, 3, 5))
    W = work_matrix(J)
    assert np.allclose(W, sum(J[p].T @ J[p] for p in range(7)) / 7)


def test_predicted_rms_matches_the_observability_prediction():
    """tr(W C) over work poses = the Cramér–Rao figure of core.observability (CONVENTIONS.md)."""
    blk = information_blocks(MODEL, Q, "position", P9, NOISE)
    work = work_region(MODEL, QW, blk.parameters)
    E = error_propagation(MODEL, Q, "position", list(blk.parameters), NOISE).E
    X = E.T @ E
    J = pose_jacobian(MODEL, QW, list(blk.parameters), orientation=False)[0]
    assert predicted_rms_mm(work.W, X) == pytest.approx(observability_rms(E, J), rel=1e-10)
    # the accuracy map's per-pose variances average to the same figure
    std = tcp_std_mm(work.J, X)
    assert np.mean(std**2) == pytest.approx(predicted_variance(work.W, X), rel=1e-10)
    assert std[3] ** 2 == pytest.approx(np.trace(J[3] @ np.linalg.inv(X) @ J[3].T), rel=1e-9)


def test_orientation_rows_are_weighted_in_mm_per_degree():
    blk = information_blocks(MODEL, Q, "position", P9, NOISE)
    pos = work_region(MODEL, QW, blk.parameters)
    both = work_region(MODEL, QW, blk.parameters, orientation_mm_per_deg=2.0)
    J6 = pose_jacobian(MODEL, QW, list(blk.parameters), orientation=True)[0]
    ori = J6[:, 3:] * (2.0 * 180.0 / math.pi)
    expected = pos.W + np.einsum("pki,pkj->ij", ori, ori) / len(QW)
    assert np.allclose(both.W, expected, rtol=1e-12, atol=1e-12 * np.abs(expected).max())
    with pytest.raises(InputError) as err:
        work_region(MODEL, QW, blk.parameters, orientation_mm_per_deg=0)
    assert err.value.field == "work.orientation_mm_per_deg"


def test_work_poses_outside_the_limits_are_refused_by_field():
    q = QW.copy()
    q[4, 1] = 130.0  # joint 2 of the seed robot: ±120°
    with pytest.raises(InputError) as err:
        check_work_q(MODEL, q)
    assert err.value.field == "work.q[4][1]"
    assert "130" in err.value.message and "120" in err.value.message
    with pytest.raises(InputError) as err:
        check_work_q(MODEL, np.zeros((2, 5)))
    assert err.value.field == "work.q"
    with pytest.raises(InputError):
        check_work_q(MODEL, np.zeros((0, 6)))


def test_work_poses_in_a_box_are_within_limits_and_the_box():
    tcp = tcp_positions(MODEL, Q)
    centre = np.median(tcp, axis=0)
    lo, hi = centre - 150.0, centre + 150.0
    q = work_poses_in_box(MODEL, lo, hi, 20, seed=0)
    assert q.shape[1] == 6 and 0 < q.shape[0] <= 20
    check_work_q(MODEL, q)
    t = tcp_positions(MODEL, q)
    assert np.all((t >= lo - 1e-9) & (t <= hi + 1e-9))
    with pytest.raises(InputError) as err:
        work_poses_in_box(MODEL, [5e4, 5e4, 5e4], [5e4 + 1, 5e4 + 1, 5e4 + 1], 5, seed=0)
    assert err.value.field == "work.box"
    with pytest.raises(InputError) as err:
        work_poses_in_box(MODEL, hi, lo, 5)
    assert err.value.field == "work.box.max"
    with pytest.raises(InputError) as err:
        work_poses_in_box(MODEL, lo, hi, 0)
    assert err.value.field == "work.box.count"


def test_accuracy_map_after_is_never_worse_than_before():
    blk = information_blocks(MODEL, Q, "position", P9, NOISE)
    work = work_region(MODEL, QW, blk.parameters)
    X0 = prior_information(MODEL, Q[:10], "position", blk.parameters, NOISE)
    X1 = X0 + prior_information(MODEL, Q[10:], "position", blk.parameters, NOISE)
    amap = accuracy_map(work, X0, X1)
    assert amap.std_after_mm.shape == (len(QW),)
    assert np.all(amap.std_after_mm <= amap.std_before_mm * (1 + 1e-12))
    assert np.all(np.isinf(tcp_std_mm(work.J, np.zeros_like(X0))))


def test_prior_information_is_the_gram_of_the_blocks():
    blk = information_blocks(MODEL, Q, ["x", "position", "pose"] * 10, P9, NOISE)
    X0 = prior_information(MODEL, Q, ["x", "position", "pose"] * 10, blk.parameters, NOISE)
    assert np.allclose(X0, np.einsum("nri,nrj->ij", blk.U, blk.U))
    assert blk.U.shape == (30, 6, len(P9))
    assert np.all(blk.U[0, 1:] == 0)  # an x pose has one row, the rest padded


def test_nearest_work_poses():
    tcp = np.array([[0.0, 0, 0], [10, 0, 0], [1, 0, 0], [2, 0, 0], [-9, 0, 0]])
    assert nearest_work_poses(tcp, 0.4).tolist() == [0, 2]  # median x = 1; ties by index


def test_puma_work_region_uses_its_own_limits():
    puma = load_example("puma560")
    q = np.zeros((1, 6))
    q[0, 1] = 50.0  # joint 2: [-225, 45]
    with pytest.raises(InputError) as err:
        check_work_q(puma, q, field="work.q")
    assert err.value.field == "work.q[0][1]"
