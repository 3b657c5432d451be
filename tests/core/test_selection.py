"""Pose selection: exhaustive optima, certified bounds, required poses, seeds, time limits."""

from __future__ import annotations

import dataclasses
import itertools
import math

import numpy as np
import pytest

from core.candidates import expand_kinds, generate_candidates
from core.jacobian import error_propagation
from core.measurements import Noise
from core.observability import observability_indices
from core.robot import load_example
from core.selection import (
    STATUSES,
    SelectionError,
    _cholesky_cm,
    _DCriterion,
    _DState,
    _logdet_sym,
    _Outs,
    _pair_gains_d,
    _stable_top,
    gram,
    logdet_batch,
    pose_blocks,
    select_blocks,
    select_poses,
    work_blocks,
)

MODEL = load_example("seed")
P8 = ["j2.theta", "j2.a", "j3.theta", "j3.d", "j4.d", "j5.d", "tool.x", "tool.z"]
P4 = ["j2.a", "j3.d", "j4.d", "tool.z"]
TINY = [("position", P8), ("xyz", P4)]


def _tiny_q(seed: int, n: int = 12) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-120, 120, (n, 6))


def _subset_values(q, kinds, params, count, required=()):
    """Exhaustive: (logdet, λ_min, tr X⁻¹) for every subset of ``count`` containing required."""
    ep = error_propagation(MODEL, q, expand_kinds(kinds, len(q)), params)
    n = len(q)
    free = [i for i in range(n) if i not in set(required)]
    out = []
    for rest in itertools.combinations(free, count - len(required)):
        subset = tuple(sorted(tuple(required) + rest))
        E = ep.E[np.isin(ep.row_pose, subset)]
        X = E.T @ E
        sign, ld = np.linalg.slogdet(X)
        lam = np.linalg.eigvalsh(X)[0]
        tr = float(np.trace(np.linalg.inv(X))) if sign > 0 and lam > 1e-12 else math.inf
        out.append((subset, ld if sign > 0 else -math.inf, lam, tr))
    return out


@pytest.mark.parametrize("kinds,params", TINY)
def test_tiny_cases_exchange_optimal_in_most_seeds_and_bound_valid_in_all(kinds, params):
    exchange_hits = auto_hits = 0
    seeds = range(12)
    for seed in seeds:
        q = _tiny_q(seed)
        opt = max(v[1] for v in _subset_values(q, kinds, params, 5))
        ex = select_poses(MODEL, q, kinds, 5, method="exchange", parameters=params)
        auto = select_poses(MODEL, q, kinds, 5, method="auto", parameters=params, seed=seed)
        assert ex.logdet <= opt + 1e-7 and auto.logdet <= opt + 1e-7
        exchange_hits += ex.logdet >= opt - 1e-7
        auto_hits += auto.logdet >= opt - 1e-7
        assert auto.bound is not None
        assert auto.bound.logdet_upper >= opt - 1e-9, (seed, auto.bound, opt)
        assert 0 < auto.bound.d_efficiency <= 1.0
    assert exchange_hits >= 0.6 * len(seeds)
    assert auto_hits >= 0.9 * len(seeds)


def test_tiny_cases_with_required_poses():
    for seed in range(6):
        q = _tiny_q(100 + seed)
        required = [int(i) for i in np.random.default_rng(seed).choice(12, 2, replace=False)]
        vals = _subset_values(q, "position", P8, 5, required)
        opt = max(v[1] for v in vals)
        for method in ("greedy", "exchange", "relaxation", "auto"):
            r = select_poses(
                MODEL, q, "position", 5, method=method, required=required, parameters=P8, seed=1
            )
            assert set(required) <= set(r.selected.tolist())
            assert list(r.selected[:2]) == required
            assert len(set(r.selected.tolist())) == 5
            assert r.logdet <= opt + 1e-7
            if r.bound is not None:
                assert r.bound.logdet_upper >= opt - 1e-9


@pytest.mark.parametrize("criterion", ["E", "A"])
def test_tiny_cases_e_and_a_criteria(criterion):
    hits = 0
    for seed in range(8):
        q = _tiny_q(200 + seed)
        vals = _subset_values(q, "position", P8, 5)
        r = select_poses(MODEL, q, "position", 5, criterion=criterion, parameters=P8, seed=0)
        assert r.criterion == criterion and r.bound is not None
        if criterion == "E":
            opt = max(v[2] for v in vals)
            assert r.criterion_value <= opt * (1 + 1e-7)
            hits += r.criterion_value >= opt * (1 - 1e-6)
            assert r.bound.criterion_bound >= opt * (1 - 1e-9)
        else:
            opt = min(v[3] for v in vals)
            assert r.criterion_value >= opt * (1 - 1e-7)
            hits += r.criterion_value <= opt * (1 + 1e-6)
            assert r.bound.criterion_bound <= opt * (1 + 1e-9)
        assert 0 <= r.bound.criterion_efficiency <= 1
        best_ld = max(v[1] for v in vals)
        assert r.bound.logdet_upper >= best_ld - 1e-9
    assert hits >= 5


def test_greedy_matches_naive_greedy():
    c = generate_candidates(MODEL, 120, "position", seed=3)
    prob = pose_blocks(MODEL, c.q_deg, c.kinds, None, None)
    U, _ = work_blocks(prob.U, 20, "D")
    delta = 1e-7
    chosen: list[int] = []
    for _ in range(20):
        best, best_v = -1, -math.inf
        for i in range(len(U)):
            if i in chosen:
                continue
            X = delta * np.eye(U.shape[2]) + gram(U, np.array(chosen + [i]))
            v = np.linalg.slogdet(X)[1]
            if v > best_v:
                best, best_v = i, v
        chosen.append(best)
    r = select_poses(MODEL, c.q_deg, c.kinds, 20, method="greedy")
    assert r.selected.tolist() == chosen


def test_exchange_result_is_a_local_optimum_of_all_single_swaps():
    c = generate_candidates(MODEL, 60, "xyz", seed=5)
    r = select_poses(MODEL, c.q_deg, c.kinds, 30, method="exchange")
    ep = error_propagation(MODEL, c.q_deg, c.kinds, list(r.parameters))
    sel = r.selected.tolist()
    base = r.logdet
    assert (
        abs(
            base
            - np.linalg.slogdet(
                ep.E[np.isin(ep.row_pose, sel)].T @ ep.E[np.isin(ep.row_pose, sel)]
            )[1]
        )
        < 1e-8
    )
    for j in sel:
        for i in set(range(60)) - set(sel):
            s = [i if k == j else k for k in sel]
            E = ep.E[np.isin(ep.row_pose, s)]
            assert np.linalg.slogdet(E.T @ E)[1] <= base + 1e-6


def test_reported_indices_match_an_independent_computation():
    c = generate_candidates(MODEL, 400, "position", seed=2)
    r = select_poses(MODEL, c.q_deg, c.kinds, 30, method="exchange")
    ep = error_propagation(MODEL, c.q_deg[r.selected], "position", list(r.parameters))
    ind = observability_indices(ep.E, 30)
    assert ind.logdet == pytest.approx(r.logdet, abs=1e-9)
    assert ind.O1 == pytest.approx(r.indices.O1, rel=1e-12)
    assert set(r.unidentifiable) | set(r.parameters) == set(MODEL.parameter_names())
    assert "tool.rx" in r.unidentifiable  # position rows do not see the tool's rotation


def test_noise_whitening_shifts_logdet_and_keeps_the_selection():
    c = generate_candidates(MODEL, 300, "position", seed=4)
    plain = select_poses(MODEL, c.q_deg, c.kinds, 25, method="exchange")
    noisy = select_poses(
        MODEL, c.q_deg, c.kinds, 25, method="exchange", noise=Noise(position_mm=0.1)
    )
    assert noisy.selected.tolist() == plain.selected.tolist()
    L = len(plain.parameters)
    assert noisy.logdet == pytest.approx(plain.logdet + 2 * L * math.log(10.0), abs=1e-6)


def test_same_seed_same_result_and_required_kept_on_a_larger_case():
    c = generate_candidates(MODEL, 400, "xyz", seed=7)
    req = [3, 50, 399]
    a = select_poses(MODEL, c.q_deg, c.kinds, 40, required=req, seed=11, restarts=4)
    b = select_poses(MODEL, c.q_deg, c.kinds, 40, required=req, seed=11, restarts=4)
    assert a.selected.tolist() == b.selected.tolist()
    assert a.logdet == b.logdet
    assert a.selected[:3].tolist() == req
    assert a.status in STATUSES and a.status == "converged" and not a.time_limited
    assert a.bound is not None and a.bound.logdet_upper >= a.logdet
    assert a.logdet >= a.greedy_logdet - 1e-9


def test_time_limit_returns_a_valid_flagged_result():
    c = generate_candidates(MODEL, 6000, "position", seed=9)
    r = select_poses(MODEL, c.q_deg, c.kinds, 60, time_limit_s=0.05, required=[7])
    assert r.time_limited and r.status == "time_limit"
    assert r.selected.size == 60 and len(set(r.selected.tolist())) == 60
    assert r.selected[0] == 7
    assert math.isfinite(r.logdet)
    assert r.elapsed_s < 3.0


def test_selected_sets_beat_random_subsets_by_far():
    c = generate_candidates(MODEL, 1000, "xyz", seed=1)
    r = select_poses(MODEL, c.q_deg, c.kinds, 60, method="exchange")
    ep = error_propagation(MODEL, c.q_deg, c.kinds, list(r.parameters))
    rng = np.random.default_rng(0)
    o1 = []
    for _ in range(200):
        s = rng.choice(1000, 60, replace=False)
        o1.append(observability_indices(ep.E[np.isin(ep.row_pose, s)], 60).O1)
    assert r.indices.O1 > 1.1 * np.median(o1)  # O1 is a geometric mean: 1.1 is ~5 nats of logdet
    assert r.indices.O1 > max(o1)


def test_caller_mistakes_name_the_field():
    q = _tiny_q(0)
    with pytest.raises(SelectionError, match="count"):
        select_poses(MODEL, q, "position", 13, parameters=P8)
    with pytest.raises(SelectionError, match="count"):
        select_poses(MODEL, q, "position", 2, required=[0, 1, 2], parameters=P8)
    with pytest.raises(SelectionError, match="count"):
        select_poses(MODEL, q, "x", 3, parameters=P8)  # 3 rows for 8 parameters
    with pytest.raises(SelectionError, match="parameters.*tool.rx"):
        select_poses(MODEL, q, "position", 5, parameters=P8 + ["tool.rx"])
    with pytest.raises(SelectionError, match="required"):
        select_poses(MODEL, q, "position", 5, required=[1, 1], parameters=P8)
    with pytest.raises(SelectionError, match="required"):
        select_poses(MODEL, q, "position", 5, required=[12], parameters=P8)
    with pytest.raises(SelectionError, match="criterion"):
        select_poses(MODEL, q, "position", 5, criterion="Q", parameters=P8)
    with pytest.raises(SelectionError, match="method"):
        select_poses(MODEL, q, "position", 5, method="magic", parameters=P8)
    with pytest.raises(SelectionError, match="time_limit_s"):
        select_poses(MODEL, q, "position", 5, time_limit_s=-1, parameters=P8)
    with pytest.raises(SelectionError, match="kinds"):
        select_poses(MODEL, q, ["x", "y"], 5, parameters=P8)
    with pytest.raises(ValueError, match="parameters"):
        select_poses(MODEL, q, "position", 5, parameters=["j9.a"])


def test_mixed_kinds_and_pose_rows():
    c = generate_candidates(MODEL, 200, ["pose", "position", "x", "z"], seed=2)
    r = select_poses(MODEL, c.q_deg, c.kinds, 20, method="auto", restarts=2, seed=0)
    assert r.bound is not None and r.bound.logdet_upper >= r.logdet
    assert "tool.rx" in r.parameters  # orientation rows identify the tool rotation
    assert math.isfinite(r.logdet)


def test_logdet_batch_closed_forms_match_slogdet():
    rng = np.random.default_rng(0)
    for r in (1, 2, 3, 5):
        A = rng.standard_normal((50, r, r))
        S = np.eye(r) + A @ A.transpose(0, 2, 1)
        assert np.allclose(logdet_batch(S), np.linalg.slogdet(S)[1])


def test_criterion_objects_add_gains_match_direct_values():
    rng = np.random.default_rng(1)
    U = rng.standard_normal((30, 3, 5))
    crit = _DCriterion(U, 1e-7)
    X = crit.base(np.arange(4))
    gains = crit.add_gains(X, np.arange(4, 30))
    direct = [crit.value(X + U[i].T @ U[i]) - crit.value(X) for i in range(4, 30)]
    assert np.allclose(gains, direct)


def test_edge_counts_and_time_limited_relaxation():
    c = generate_candidates(MODEL, 40, "position", seed=0)
    full = select_poses(MODEL, c.q_deg, c.kinds, 40)
    assert sorted(full.selected.tolist()) == list(range(40))
    assert full.bound is not None and full.bound.logdet_upper == pytest.approx(
        full.logdet, abs=1e-6
    )
    req = list(range(20))
    fixed = select_poses(MODEL, c.q_deg, c.kinds, 20, required=req, method="exchange")
    assert fixed.selected.tolist() == req
    big = generate_candidates(MODEL, 4000, "xyz", seed=1)
    r = select_poses(MODEL, big.q_deg, big.kinds, 40, method="relaxation", time_limit_s=0.05)
    assert r.time_limited and r.status == "time_limit" and len(set(r.selected.tolist())) == 40
    assert r.bound is not None and r.bound.logdet_upper >= r.logdet


def test_component_major_logdet_and_cholesky_match_slogdet():
    rng = np.random.default_rng(3)
    for r in (1, 2, 3, 4, 6):
        A = rng.standard_normal((40, r, r))
        S = np.eye(r) + A @ A.transpose(0, 2, 1)
        ref = np.linalg.slogdet(S)[1]
        S_cm = np.ascontiguousarray(S.transpose(1, 2, 0))  # (r, r, 40)
        assert np.allclose(_logdet_sym(S_cm), ref)
        R, ld = _cholesky_cm(S_cm)
        assert np.allclose(ld, ref)
        Rl = np.tril(R.transpose(2, 0, 1))
        assert np.allclose(Rl @ Rl.transpose(0, 2, 1), S)
    bad = np.ascontiguousarray(-np.eye(4)[:, :, None].repeat(2, axis=2))  # not PD
    assert np.all(_logdet_sym(bad) == -np.inf) and np.all(_cholesky_cm(bad)[1] == -np.inf)


@pytest.mark.parametrize("r,q_min", [(1, None), (3, None), (6, None), (3, 2.0)])
def test_d_state_updates_and_pair_gains_match_direct_determinants(r, q_min, monkeypatch):
    if q_min is not None:  # every Q_j "unsafe": the untransformed fallback of _Outs
        monkeypatch.setattr("core.selection.d_kernels._Q_MIN", q_min)
    rng = np.random.default_rng(r)
    U = rng.standard_normal((60, r, 7)) / math.sqrt(6)
    Ut = np.ascontiguousarray(U.transpose(2, 1, 0))
    sel = np.arange(12)
    state = _DState(U, Ut, sel[:10], 1e-7)
    state.update(10, None)
    state.update(11, 3)  # a swap: Woodbury with an indefinite G
    sel = np.array([0, 1, 2, 4, 5, 6, 7, 8, 9, 10, 11])
    X = 1e-7 * np.eye(7) + gram(U, sel)
    P_ref = np.matmul(U @ np.linalg.inv(X), U.transpose(0, 2, 1))
    assert np.allclose(state.P.transpose(2, 0, 1), P_ref, atol=1e-9)
    ld_x = np.linalg.slogdet(X)[1]
    block = np.arange(12, 60)
    out = sel[2:]
    direct = np.array(
        [
            [np.linalg.slogdet(X + U[i].T @ U[i] - U[j].T @ U[j])[1] - ld_x for j in out]
            for i in block
        ]
    )
    ld_i = state.add_gains()[block]
    exact = _pair_gains_d(state, block, ld_i, _Outs.of(state, out), -np.inf)
    assert np.allclose(exact, direct, atol=1e-9)
    # with a floor, pairs at or below it may be left out (−inf), the others are exact
    floor = float(np.quantile(direct, 0.7))
    pruned = _pair_gains_d(state, block, ld_i, _Outs.of(state, out), floor)
    kept = np.isfinite(pruned)
    assert np.all(kept[direct > floor])
    assert np.allclose(pruned[kept], direct[kept], atol=1e-9)


def test_stable_top_is_the_stable_argsort_prefix_with_ties():
    rng = np.random.default_rng(5)
    g = np.round(rng.standard_normal(500), 1)  # many exact ties
    g[rng.choice(500, 40, replace=False)] = -np.inf
    for k in (1, 7, 100, 459, 460, 500):
        assert np.array_equal(_stable_top(g, k), np.argsort(-g, kind="stable")[:k])


# ============================================================== block-level API, determinism
def _random_blocks(seed: int, n: int = 200, r: int = 2, L: int = 8) -> np.ndarray:
    return np.random.default_rng(seed).standard_normal((n, r, L))


def test_select_blocks_on_a_non_kinematic_regressor():
    U = _random_blocks(0)
    U[::3, 1] = 0.0  # every third candidate measures one row only (zero-padded)
    r = select_blocks(U, 20, method="auto")
    assert r.selected.size == 20 and len(set(r.selected.tolist())) == 20
    rows = U[r.selected].reshape(-1, 8)
    assert r.logdet == pytest.approx(np.linalg.slogdet(rows.T @ rows)[1], abs=1e-9)
    assert r.parameters == tuple(f"u{k}" for k in range(8)) and r.unidentifiable == ()
    assert r.status == "converged" and r.message
    assert r.bound is not None and r.bound.logdet_upper >= r.logdet
    assert r.bound.status in STATUSES and r.bound.method == "first_order"
    # far better than random subsets of the same size
    rng = np.random.default_rng(1)
    rand = [np.linalg.slogdet(gram(U, rng.choice(200, 20, replace=False)))[1] for _ in range(200)]
    assert r.logdet > max(rand)


@pytest.mark.parametrize("seed", range(4))
def test_select_blocks_bound_holds_against_exhaustive_search_on_random_blocks(seed):
    U = _random_blocks(seed, n=11, r=2, L=4) * np.array([1e-3, 1.0, 10.0, 1e3])
    best = max(
        np.linalg.slogdet(gram(U, np.array(s)))[1]
        for s in itertools.combinations(range(11), 4)
        if seed in s
    )
    r = select_blocks(U, 4, required=[seed], seed=seed)
    assert r.selected[0] == seed and best - 1e-7 <= r.logdet <= best + 1e-7
    assert r.bound is not None and r.bound.logdet_upper >= best - 1e-9


@pytest.mark.parametrize("method", ["greedy", "exchange", "auto", "relaxation"])
def test_select_blocks_on_the_pose_blocks_equals_select_poses(method):
    c = generate_candidates(MODEL, 300, "xyz", seed=3)
    noise = Noise(position_mm=0.02)
    blocks = pose_blocks(MODEL, c.q_deg, c.kinds, None, noise)
    a = select_poses(MODEL, c.q_deg, c.kinds, 30, method=method, noise=noise, required=[4])
    b = select_blocks(blocks.U, 30, method=method, required=[4], names=blocks.parameters)
    assert a.selected.tolist() == b.selected.tolist()
    assert a.logdet == b.logdet and a.parameters == b.parameters
    assert a.unidentifiable == blocks.unidentifiable and b.unidentifiable == ()
    if method in ("auto", "relaxation"):
        assert a.bound is not None and b.bound is not None
        # everything but the clock: the same certificate
        assert dataclasses.replace(a.bound, elapsed_s=0.0) == dataclasses.replace(
            b.bound, elapsed_s=0.0
        )
    else:
        assert a.bound is None and b.bound is None


def test_greedy_and_exchange_carry_the_bound_when_asked_and_select_the_same():
    U = _random_blocks(5, n=300, r=3, L=6)
    for method in ("greedy", "exchange"):
        plain = select_blocks(U, 25, method=method)
        with_bound = select_blocks(U, 25, method=method, bound=True)
        assert plain.bound is None
        assert with_bound.selected.tolist() == plain.selected.tolist()
        assert with_bound.bound is not None
        assert with_bound.bound.logdet_upper >= with_bound.logdet
        assert 0 < with_bound.bound.d_efficiency <= 1


def test_same_request_same_answer_without_a_seed():
    # The README's case, smaller: auto's restarts draw from the default seed, and no phase
    # stops on the clock unless time_limit_s is reached.
    c = generate_candidates(MODEL, 300, "xyz", seed=1)
    noise = Noise(position_mm=0.02)
    runs = [
        select_poses(MODEL, c.q_deg, c.kinds, 30, noise=noise, time_limit_s=60, seed=s)
        for s in (None, None, 0)
    ]
    assert runs[0].selected.tolist() == runs[1].selected.tolist() == runs[2].selected.tolist()
    assert runs[0].logdet == runs[1].logdet == runs[2].logdet
    assert runs[0].bound.logdet_upper == runs[1].bound.logdet_upper
    assert all(r.status == "converged" and not r.time_limited for r in runs)


def test_select_blocks_errors_are_typed_and_name_the_field():
    from core.errors import InputError
    from core.errors import SelectionError as CoreSelectionError

    assert SelectionError is CoreSelectionError
    U = _random_blocks(0, n=20, r=1, L=4)
    cases = [
        (lambda: select_blocks(U[0], 3), "U"),
        (lambda: select_blocks(np.where(np.eye(20, 1, -3)[:, :, None] > 0, np.nan, U), 5), "U"),
        (lambda: select_blocks(np.concatenate([U, 0 * U[:, :, :1]], axis=2), 5), "U"),
        (
            lambda: select_blocks(np.concatenate([U, 0 * U[:, :, :1]], axis=2), 5, criterion="E"),
            "U",
        ),
        (lambda: select_blocks(U, 3), "count"),  # 3 rows for 4 columns
        (lambda: select_blocks(U, 21), "count"),
        (lambda: select_blocks(U, 5, required=[2, 2]), "required[1]"),
        (lambda: select_blocks(U, 5, criterion="Q"), "criterion"),
        (lambda: select_blocks(U, 5, method="magic"), "method"),
        (lambda: select_blocks(U, 5, seed=-1), "seed"),
        (lambda: select_blocks(U, 5, restarts=-1), "restarts"),
        (lambda: select_blocks(U, 5, time_limit_s=0), "time_limit_s"),
        (lambda: select_blocks(U, 5, names=["a"]), "names"),
    ]
    for call, field in cases:
        with pytest.raises(CoreSelectionError) as info:
            call()
        assert isinstance(info.value, InputError) and info.value.field == field, (field, info)
