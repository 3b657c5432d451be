"""The measuring order: a permutation, never longer than the order given, optimal against
exhaustive search on small cases, and the travel figure recomputed independently."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from core.errors import InputError
from core.measuring_order import joint_travel_deg, measuring_order


def _brute_force(q: np.ndarray, start: np.ndarray) -> float:
    return min(joint_travel_deg(q[list(p)], start) for p in itertools.permutations(range(len(q))))


@pytest.mark.parametrize("seed", range(6))
def test_order_is_optimal_on_small_cases(seed):
    rng = np.random.default_rng(seed)
    q = rng.uniform(-150, 150, size=(7, 6))
    start = np.zeros(6)
    result = measuring_order(q)
    assert sorted(result.order.tolist()) == list(range(7))
    assert result.status == "converged"
    # The reported travel is the path's travel, and is the exhaustive optimum (0.01° grid).
    assert result.travel_deg == pytest.approx(joint_travel_deg(q[result.order], start))
    assert result.travel_deg == pytest.approx(_brute_force(q, start), abs=0.05)
    assert result.given_travel_deg == pytest.approx(joint_travel_deg(q, start))


def test_large_sets_are_shorter_than_given_and_start_where_asked():
    rng = np.random.default_rng(3)
    q = rng.uniform(-120, 120, size=(150, 6))  # above the local-search size: cheapest arc
    result = measuring_order(q)
    assert sorted(result.order.tolist()) == list(range(150))
    assert result.travel_deg < 0.7 * result.given_travel_deg
    start = q[42] + 0.5
    assert measuring_order(q, start_deg=start).order[0] == 42


def test_bad_input_names_the_field():
    with pytest.raises(InputError) as err:
        measuring_order(np.full((2, 3), np.nan))
    assert err.value.field == "q"
    with pytest.raises(InputError) as err:
        measuring_order(np.zeros((2, 3)), start_deg=np.zeros(2))
    assert err.value.field == "start"
