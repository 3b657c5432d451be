"""Search strategies on a criterion: greedy, Fedorov exchange, and the restarts of ``auto``.

* greedy: add the candidate with the best exact gain (D: :func:`core.selection.d_kernels.
  greedy_d`; A: Woodbury; E: exact λ_min on a shortlist ranked by the first-order increase
  ``vᵀA_iv``).
* exchange (Fedorov): swap a selected pose j out and a candidate i in while it improves
  (D: :func:`core.selection.d_kernels.exchange_d`; A and E screen pairs by the first-order
  (concavity) bound ``gain(i, j) ≤ t_i − t_j``, E also evaluates only a shortlist).
* restarts: from the best selection, alternately a perturbation (drop
  :data:`PERTURB_FRACTION` of S, refill greedily, exchange) and a randomized rounding of the
  relaxation's z (Gumbel top-M), keeping the best. Their number is fixed (count-based), the
  random draws come from the caller's seed; the clock stops them only at the time limit.
"""

from __future__ import annotations

import numpy as np

from core.selection.budget import MAX_SWAPS, Clock, ExchangeOutcome
from core.selection.criteria import _Criterion, _DCriterion, _ECriterion
from core.selection.d_kernels import CHUNK_ELEMENTS, _exchange_d, _greedy_d
from core.vocabulary import Status

#: Default number of perturbation restarts of ``auto`` (D).
DEFAULT_RESTARTS = 48
#: Default restarts for the E and A criteria (their exchange is slower).
DEFAULT_RESTARTS_EA = 6
#: Candidates beyond the selection and the relaxation's support in the restarts' pool (+ 4M).
POOL_EXTRA = 200
#: Relaxed weights above this count as the relaxation's support (the pool's first source).
SUPPORT_MIN_Z = 1e-6
#: Fraction of the free selected poses a perturbation restart drops (at least PERTURB_MIN).
PERTURB_FRACTION = 0.2
PERTURB_MIN = 2
#: Floor of z in the Gumbel keys ``ln z_i + G_i`` (z = 0 ranks last, not −inf).
Z_FLOOR = 1e-300
#: Candidates in the first (small) chunk of an E/A exchange iteration.
FIRST_CHUNK = 32
#: E/A exchange: swaps between recomputations of X from scratch (drift of the running sum).
X_REFRESH_SWAPS = 25
#: E greedy: while λ_min(X) ≤ this × δ, X is singular in effect and picks follow the D gains.
E_SINGULAR_FACTOR = 10.0


def greedy(
    crit: _Criterion,
    count: int,
    start: np.ndarray,
    clock: Clock,
    banned: np.ndarray | None = None,
) -> np.ndarray:
    """Forward selection from ``start`` up to ``count`` poses; returns indices in pick order.

    D and A evaluate every candidate's exact gain by a rank-r update; E evaluates λ_min exactly
    on a shortlist ranked by the first-order bound (the regularized D gain while singular).
    On the time limit the remaining picks are the best by the current gains, all at once.
    """
    U = crit.U
    N = U.shape[0]
    selected = [int(i) for i in start]
    taken = np.zeros(N, dtype=bool)
    taken[selected] = True
    if banned is not None:
        taken_or_banned = taken | banned
    else:
        taken_or_banned = taken.copy()
    if int((~taken_or_banned).sum()) < count - len(selected):
        taken_or_banned = taken.copy()  # not enough candidates without the banned ones
    if crit.name == "D":
        picked = _greedy_d(
            U, crit.component_major(), count, selected, ~taken_or_banned, clock, crit.delta
        )
        if clock.progress.active:
            clock.progress.offer(crit.value(crit.base(picked)), picked)
        return picked
    X = crit.base(np.array(selected, dtype=int))
    d_crit = _DCriterion(U, crit.delta)
    while len(selected) < count:
        avail = np.flatnonzero(~taken_or_banned)
        if clock.over():
            need = count - len(selected)
            gains = d_crit.add_gains(X, avail)
            pick = avail[np.argsort(-gains, kind="stable")[:need]]
            selected.extend(int(i) for i in pick)
            break
        if crit.name == "A":
            gains = crit.add_gains(X, avail)
            best = int(avail[np.argmax(gains)])
        elif crit.value(X) <= E_SINGULAR_FACTOR * crit.delta:  # E while singular: D gains
            gains = d_crit.add_gains(X, avail)
            best = int(avail[np.argmax(gains)])
        else:  # E: exact λ_min on a shortlist ranked by the first-order increase vᵀA_iv
            t, _ = crit.first_order(X)
            ta = t[avail]
            k = min(_ECriterion.shortlist, avail.size)
            short = avail[np.argpartition(-ta, k - 1)[:k]] if k < avail.size else avail
            gains = crit.add_gains(X, short)
            best = int(short[np.argmax(gains)])
        selected.append(best)
        taken_or_banned[best] = True
        X = X + U[best].T @ U[best]
        if clock.progress.due():
            clock.progress.tick(len(selected) / count)
    if clock.progress.active:
        picked = np.array(selected, dtype=int)
        clock.progress.offer(crit.value(crit.base(picked)), picked)
    return np.array(selected, dtype=int)


def exchange(
    crit: _Criterion,
    selected: np.ndarray,
    n_fixed: int,
    clock: Clock,
    max_swaps: int = MAX_SWAPS,
) -> ExchangeOutcome:
    """Fedorov exchange: apply an improving swap until none improves.

    ``selected[:n_fixed]`` are required and never swapped out. Candidates are taken in
    descending first-order score t (32 first, then in chunks); each chunk's pairs with every
    free selected pose are evaluated exactly and the best swap of the first chunk that improves
    is applied. The bound ``gain(i, j) ≤ t_i − t_j`` ends the search when no remaining
    candidate can improve (E: at most :attr:`_ECriterion.exchange_shortlist` candidates).
    """
    if crit.name == "D":
        done = _exchange_d(
            crit.U, crit.component_major(), selected, n_fixed, clock, crit.delta, max_swaps
        )
        clock.progress.offer(done.value, done.selected)
        return done
    U = crit.U
    N, r, _ = U.shape
    sel = np.array(selected, dtype=int)
    X = crit.base(sel)
    value = crit.value(X)
    swaps = 0
    status: Status = "converged"
    free_pos = np.arange(n_fixed, sel.size)
    if free_pos.size == 0 or sel.size >= N:
        return ExchangeOutcome(sel, value, 0, status)
    while True:
        if clock.over():
            status = "time_limit"
            break
        if swaps >= max_swaps:
            status = "iteration_limit"
            break
        t, cache = crit.first_order(X)
        out = sel[free_pos]
        t_out_min = float(t[out].min())
        mask = np.ones(N, dtype=bool)
        mask[sel] = False
        cand = np.flatnonzero(mask)
        cand = cand[np.argsort(-t[cand], kind="stable")]
        tol = crit.tolerance(value)
        best_pair = None
        per_pair = crit.L**2 if crit.name == "E" else (2 * r) ** 2
        chunk = max(1, CHUNK_ELEMENTS // (out.size * per_pair))
        edges = [0, min(FIRST_CHUNK, cand.size, chunk)]
        while edges[-1] < cand.size:
            edges.append(min(edges[-1] + chunk, cand.size))
        evaluated = 0
        for lo, hi in zip(edges[:-1], edges[1:], strict=True):
            block = cand[lo:hi]
            if t[block[0]] - t_out_min <= tol:  # no remaining pair can improve
                break
            if crit.name == "E" and evaluated >= _ECriterion.exchange_shortlist:
                break
            g = crit.pair_gains(X, cache, block, out)
            evaluated += block.size
            k = int(np.argmax(g))
            if g.flat[k] > tol:  # the best swap of the first chunk that improves
                best_pair = (int(block[k // out.size]), int(k % out.size))
                break
            if clock.over():
                break
        if best_pair is None:
            if clock.hit:
                status = "time_limit"
            break
        i_in, pos = best_pair
        j_out = int(sel[free_pos[pos]])
        sel[free_pos[pos]] = i_in
        X = X + U[i_in].T @ U[i_in] - U[j_out].T @ U[j_out]
        X = (X + X.T) * 0.5
        if swaps % X_REFRESH_SWAPS == X_REFRESH_SWAPS - 1:
            X = crit.base(sel)
        value = crit.value(X)
        swaps += 1
        clock.progress.swapped()
        if clock.progress.due():
            clock.progress.offer(value, sel)
    out_value = crit.value(crit.base(sel))
    clock.progress.offer(out_value, sel)
    return ExchangeOutcome(sel, out_value, swaps, status)


def restart_pool(crit: _Criterion, sel: np.ndarray, z: np.ndarray | None, count: int) -> np.ndarray:
    """Candidates the restarts search over (sorted): the selection, the relaxation's support
    (z > :data:`SUPPORT_MIN_Z`, at most k = :data:`POOL_EXTRA` + 4M of the largest z) and the
    k largest leverages ``tr(X_S⁻¹A_i)``.

    Restarts on this pool are cheap; the best result is polished over all candidates after.
    """
    N = crit.U.shape[0]
    keep = np.zeros(N, dtype=bool)
    keep[sel] = True
    k = min(N, POOL_EXTRA + 4 * count)
    if z is not None:  # the relaxation's support, at most k candidates (largest z first)
        top_z = np.argpartition(-z, k - 1)[:k] if k < N else np.arange(N)
        keep[top_z[z[top_z] > SUPPORT_MIN_Z]] = True
    t, _ = _DCriterion(crit.U, crit.delta).first_order(_DCriterion(crit.U, crit.delta).base(sel))
    keep[np.argpartition(-t, k - 1)[:k] if k < N else np.arange(N)] = True
    return np.flatnonzero(keep)


def perturbation_restarts(
    crit: _Criterion,
    sel: np.ndarray,
    n_fixed: int,
    count: int,
    restarts: int,
    clock: Clock,
    rng: np.random.Generator,
    z: np.ndarray | None = None,
) -> tuple[np.ndarray, int, int]:
    """Restarts from the best selection so far, each polished by exchange; keep improvements.

    Odd restarts (and all when no relaxed ``z`` is given) perturb the best: drop a random 20 %
    of its free poses (at least 2), refill greedily without them. Even restarts draw a fresh
    start by randomized rounding of the relaxation: the free poses with the largest
    ``ln z_i + Gumbel noise`` (a sample without replacement with probabilities ∝ z).
    """
    best = np.array(sel, dtype=int)
    best_value = crit.value(crit.base(best))
    N = crit.U.shape[0]
    n_free = count - n_fixed
    done = swaps = 0
    if n_free < 1 or N <= count:
        return best, 0, 0
    fixed = best[:n_fixed]
    free_mask = np.ones(N, dtype=bool)
    free_mask[fixed] = False
    free_idx = np.flatnonzero(free_mask)
    for k in range(restarts):
        if clock.over():
            break
        clock.progress.tick(k / restarts)
        if z is not None and k % 2 == 0:
            key = np.log(np.maximum(z[free_idx], Z_FLOOR)) + rng.gumbel(size=free_idx.size)
            start = np.concatenate([fixed, free_idx[np.argsort(-key, kind="stable")[:n_free]]])
        else:
            m = min(max(PERTURB_MIN, int(round(PERTURB_FRACTION * n_free))), n_free)
            drop = rng.choice(n_free, size=m, replace=False) + n_fixed
            banned = np.zeros(N, dtype=bool)
            banned[best[drop]] = True
            start = greedy(crit, count, np.delete(best, drop), clock, banned=banned)
        out = exchange(crit, start, n_fixed, clock)
        done += 1
        swaps += out.swaps
        if out.value > best_value + crit.tolerance(best_value):
            best, best_value = out.selected, out.value
    return best, done, swaps
