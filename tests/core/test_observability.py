import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from core.identifiability import identify
from core.jacobian import error_propagation, pose_jacobian
from core.measurements import Noise
from core.observability import (
    d_efficiency,
    logdet,
    observability_indices,
    predicted_rms_mm,
)
from core.robot import load_example

SEED = load_example("seed")


def identified(q, kinds="position", noise=None):
    ep = error_propagation(SEED, q, kinds)
    names = identify(ep.E, ep.parameters).identifiable
    return error_propagation(SEED, q, kinds, names, noise)


def poses(n, seed):
    return np.random.default_rng(seed).uniform(-150, 150, (n, 6))


def test_indices_equal_direct_svd():
    E = identified(poses(40, 0)).E
    s = np.linalg.svd(E, compute_uv=False)
    ind = observability_indices(E, 40)
    L = E.shape[1]
    assert math.isclose(ind.O1, np.prod(s ** (1 / L)) / math.sqrt(40), rel_tol=1e-10)
    assert math.isclose(ind.O2, s[-1] / s[0], rel_tol=1e-10)
    assert math.isclose(ind.O3, s[-1], rel_tol=1e-10)
    assert math.isclose(ind.O4, s[-1] ** 2 / s[0], rel_tol=1e-10)
    assert math.isclose(ind.O5, 1 / np.sum(1 / s), rel_tol=1e-10)
    assert math.isclose(ind.logdet, np.linalg.slogdet(E.T @ E)[1], rel_tol=1e-10)
    assert math.isclose(logdet(E), ind.logdet, rel_tol=1e-9)


@given(st.integers(0, 2**31))
def test_o1_is_normalized_per_pose(seed):
    q = poses(35, seed)
    once = identified(q)
    twice = error_propagation(SEED, np.vstack([q, q]), "position", once.parameters)
    assert math.isclose(
        observability_indices(once.E, 35).O1, observability_indices(twice.E, 70).O1, rel_tol=1e-9
    )


@given(st.integers(0, 2**31), st.lists(st.floats(1e-3, 1e3), min_size=27, max_size=27))
def test_o1_ranking_is_scale_free(seed, scale):
    a, b = identified(poses(30, seed)), identified(poses(30, seed + 1))
    if a.parameters != b.parameters:
        return
    scale = np.array(scale[: a.E.shape[1]] + [1.0] * max(0, a.E.shape[1] - 27))
    plain = observability_indices(a.E, 30).O1 > observability_indices(b.E, 30).O1
    scaled = observability_indices(a.E, 30, scale).O1 > observability_indices(b.E, 30, scale).O1
    assert plain == scaled


def test_rank_deficient_e_gives_zero_and_minus_inf():
    E = error_propagation(SEED, poses(10, 1), "position").E  # all 42 columns: singular
    ind = observability_indices(E, 10)
    assert ind.O1 == 0.0 and ind.logdet == -math.inf and logdet(E) == -math.inf


def test_predicted_rms_matches_monte_carlo_of_the_linear_estimator():
    q, q_eval = poses(60, 2), poses(200, 3)
    noise = Noise(position_mm=0.05)
    ep = identified(q, "position", noise)
    J_eval, _ = pose_jacobian(SEED, q_eval, ep.parameters, orientation=False)
    predicted = predicted_rms_mm(ep.E, J_eval)
    rng = np.random.default_rng(4)
    pinv = np.linalg.pinv(ep.E)
    sq = []
    for _ in range(400):  # whitened noise: unit variance per row
        eps = pinv @ rng.standard_normal(ep.E.shape[0])
        sq.append(np.mean(np.sum((J_eval @ eps) ** 2, axis=1)))
    assert math.isclose(predicted, math.sqrt(np.mean(sq)), rel_tol=0.08)


def test_d_efficiency():
    assert d_efficiency(10.0, 10.0, 5) == 1.0
    assert math.isclose(d_efficiency(9.0, 10.0, 5), math.exp(-0.2))
    assert d_efficiency(-math.inf, 10.0, 5) == 0.0


def test_assess_poses_composes_identify_indices_and_prediction():
    import pytest

    from core.identifiability import IdentifiabilityError
    from core.observability import assess_poses

    q = poses(50, 9)
    noise = Noise(position_mm=0.02)
    result = assess_poses(
        SEED, q, ["x", "y", "z"] * 16 + ["x", "y"], noise=noise, eval_q_deg=poses(100, 10)
    )
    ep = identified(q, ["x", "y", "z"] * 16 + ["x", "y"], noise)
    assert result.parameters == ep.parameters
    assert math.isclose(result.indices.O1, observability_indices(ep.E, 50).O1, rel_tol=1e-12)
    J, _ = pose_jacobian(SEED, poses(100, 10), ep.parameters, orientation=False)
    assert math.isclose(result.predicted_rms_mm, predicted_rms_mm(ep.E, J), rel_tol=1e-12)
    assert {"tool.rx", "j6.d"} <= set(result.unidentifiable)
    with pytest.raises(IdentifiabilityError, match="tool.rx"):
        assess_poses(SEED, q, "position", parameters=["j1.theta", "tool.rx"])


def test_an_empty_parameter_list_is_an_input_error_not_a_crash() -> None:
    """Found by the fuzz tests once ValueError stopped meaning 422: [] reached a reshape."""
    from core.errors import InputError
    from core.jacobian import error_propagation
    from core.observability import assess_poses
    from core.robot import load_example

    model = load_example("seed")
    with pytest.raises(InputError) as info:
        assess_poses(model, np.zeros((2, 6)), ["pose", "pose"], [])
    assert info.value.field == "parameters"
    assert error_propagation(model, np.zeros((2, 6)), "pose", []).E.shape == (12, 0)
