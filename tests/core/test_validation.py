"""Held-out validation: figures equal a direct computation, splits are seeded and disjoint,
cross-validation predicts each measurement with a fit that did not see it."""

import numpy as np
import pytest

from core.errors import InputError
from core.estimation import calibrate
from core.kinematics import tcp_positions
from core.measurements import Noise
from core.robot import load_example
from core.simulation import simulate_measurements
from core.validation import (
    cross_validate,
    fold_labels,
    holdout_split,
    position_errors_mm,
    validate,
)

NOMINAL = load_example("seed", "nominal")
REAL = load_example("seed", "real")
NOISE = Noise(position_mm=0.02, orientation_deg=0.01)


def _q(n, seed):
    lim = NOMINAL.joint_limits_deg()
    return np.random.default_rng(seed).uniform(lim[:, 0], lim[:, 1], (n, 6))


@pytest.fixture(scope="module")
def data():
    ms = simulate_measurements(REAL, _q(80, 1), "position", NOISE, seed=2)
    res = calibrate(NOMINAL, ms, noise=NOISE)
    return ms, res


def test_validate_equals_a_direct_computation(data):
    _, res = data
    kinds = np.array(["position", "x", "z", "pose"] * 10)
    q = _q(40, 3)
    vs = simulate_measurements(REAL, q, kinds, NOISE, seed=4)
    rep = validate(NOMINAL, res.model, vs)
    p = tcp_positions(res.model, q)
    d = np.empty(40)
    for i, k in enumerate(kinds):  # hand computation, one measurement at a time
        if k in ("position", "pose"):
            d[i] = np.linalg.norm(p[i] - vs.values[i, :3])
        else:
            d[i] = abs(p[i, "xyz".index(k)] - vs.values[i, 0])
    assert rep.rms_after_mm == pytest.approx(np.sqrt(np.mean(d**2)))
    assert rep.max_after_mm == pytest.approx(d.max())
    assert rep.n_coordinates == 10 * (3 + 1 + 1 + 3)
    assert rep.rms_before_mm > 10 * rep.rms_after_mm
    assert rep.source == "validation" and rep.status == "converged"


def test_holdout_split_is_seeded_disjoint_and_complete(data):
    ms, _ = data
    fit, held = holdout_split(ms, 0.25, seed=7)
    assert len(held) == 20 and len(fit) == 60
    fit2, held2 = holdout_split(ms, 0.25, seed=7)
    assert np.array_equal(held.q_deg, held2.q_deg)
    rows = {tuple(r) for r in ms.q_deg}
    got = [tuple(r) for r in fit.q_deg] + [tuple(r) for r in held.q_deg]
    assert len(set(got)) == 80 and set(got) == rows
    _, held3 = holdout_split(ms, 0.25, seed=8)
    assert not np.array_equal(held.q_deg, held3.q_deg)


@pytest.mark.parametrize("fraction", [0.0, 1.0, -0.1, 0.001, float("nan"), "half"])
def test_bad_holdout_fraction_names_the_field(data, fraction):
    ms, _ = data
    with pytest.raises(InputError) as err:
        holdout_split(ms, fraction)
    assert err.value.field == "holdout"


def test_fold_labels_are_balanced_and_seeded():
    labels = fold_labels(23, 5, seed=1)
    assert sorted(np.bincount(labels)) == [4, 4, 5, 5, 5]
    assert np.array_equal(labels, fold_labels(23, 5, seed=1))


def test_cross_validation_predicts_each_fold_with_a_fit_that_did_not_see_it(data):
    ms, res = data
    names = list(res.parameters)
    seen = []

    def fit(subset):
        seen.append({tuple(r) for r in subset.q_deg})
        return calibrate(NOMINAL, subset, parameters=names, noise=NOISE).model

    rep = cross_validate(NOMINAL, ms, fit, folds=5, seed=3)
    labels = fold_labels(len(ms), 5, seed=3)
    assert len(seen) == 5
    for k, train in enumerate(seen):
        held = {tuple(r) for r in ms.q_deg[labels == k]}
        assert not held & train and len(train) + len(held) == len(ms)
    # Out-of-fold errors exceed the in-sample residual and match fresh validation poses.
    vs = simulate_measurements(REAL, _q(300, 9), "position", NOISE, seed=10)
    fresh = validate(NOMINAL, res.model, vs)
    assert rep.rms_after_mm > res.rms_after_mm
    assert 0.7 * fresh.rms_after_mm < rep.rms_after_mm < 1.5 * fresh.rms_after_mm
    assert rep.folds == 5 and len(rep.fold_rms_mm) == 5
    assert np.sqrt(np.mean(rep.errors_after_mm**2)) == pytest.approx(rep.rms_after_mm)
    assert rep.rms_before_mm == pytest.approx(
        np.sqrt(np.mean(position_errors_mm(NOMINAL, ms) ** 2))
    )


def test_cross_validation_refuses_too_few_measurements(data):
    ms, _ = data
    with pytest.raises(InputError) as err:
        cross_validate(NOMINAL, ms.subset(range(6)), lambda s: NOMINAL, folds=5)
    assert err.value.field == "folds"
    with pytest.raises(InputError):
        cross_validate(NOMINAL, ms, lambda s: NOMINAL, folds=1)
