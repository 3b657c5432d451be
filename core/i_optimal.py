"""Task-space (I-optimal) pose selection: minimize the predicted TCP variance where the robot works.

For candidate blocks U_i (r × L, whitened rows of E; ``A_i = U_iᵀU_i``), prior information X0
of poses already measured (L × L, PSD, may be 0) and the work matrix W (:mod:`core.task_space`),
a selection S is scored by

    f(S) = tr(W X_S⁻¹),   X_S = X0 + Σ_{i∈S} A_i                                      (I2)

(the mean predicted squared TCP error over the work poses, mm²). While X_S is singular, X is
regularized by δI (δ = :data:`REGULARIZATION` in work coordinates, as the D greedy does): the
first picks are then the ones that raise the rank where W needs it.

Updates are Woodbury rank-r steps vectorized over all candidates (:mod:`core.i_state`: the
add gains; :mod:`core.i_exchange`: the swaps). The same kernels select for D on top of a prior
(``criterion="D"``: the next best poses after some were measured).

Methods: ``greedy`` (best exact add gain, every step), ``exchange`` (greedy, then the best
improving swap of a shortlist of the best adders, or — when none improves — of every candidate,
until no swap improves: a 1-exchange local optimum), ``auto`` (exchange, a start rounded from the
relaxation's weights when given, and seeded perturbation restarts on a pool, polished over all
candidates).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from core.blas import blas_single_threaded
from core.errors import SelectionError
from core.i_exchange import exchange_i
from core.i_state import IState, WorkProblem, trace_w_inv
from core.progress import Reporter
from core.selection.budget import Clock
from core.vocabulary import Outcome, Status

#: Default perturbation restarts of ``auto``.
DEFAULT_RESTARTS = 8
#: Candidates beyond the selection and the relaxation's support in the restarts' pool (+ 4M).
POOL_EXTRA = 200
METHODS = ("auto", "greedy", "exchange")


@dataclass(frozen=True, kw_only=True)
class ISelection(Outcome):
    """An I-optimal selection (work coordinates are invisible here: values are in mm²).

    Attributes
    ----------
    selected : int array (count,), candidate indices: the required ones first, then the others
        in pick order.
    variance_mm2 : ``tr(W X_S⁻¹)`` of the selection (I2), exact (no regularization); nan for D
        without W.
    logdet : ``ln det X_S`` (caller's units; −inf when singular).
    greedy_variance_mm2 : the variance after the greedy phase.
    method : the method run.
    restarts : perturbation restarts run (auto).
    """

    selected: np.ndarray
    variance_mm2: float
    logdet: float
    greedy_variance_mm2: float
    method: str
    restarts: int = 0


# ============================================================== greedy
def greedy_i(
    prob: WorkProblem,
    count: int,
    start: np.ndarray,
    clock: Clock,
    banned: np.ndarray | None = None,
) -> np.ndarray:
    """Forward selection from ``start`` to ``count`` poses by the exact add gain; pick order.

    On the time limit the remaining picks are the best by the current gains, all at once.
    """
    N = prob.U.shape[0]
    selected = [int(i) for i in start]
    avail = np.ones(N, dtype=bool)
    avail[selected] = False
    if banned is not None and int((avail & ~banned).sum()) >= count - len(selected):
        avail &= ~banned
    state = IState(prob, np.array(selected, dtype=int))
    while len(selected) < count:
        gains = np.where(avail, state.add_gains(), -np.inf)
        if clock.over():
            need = count - len(selected)
            selected.extend(int(i) for i in np.argsort(-gains, kind="stable")[:need])
            break
        best = int(np.argmax(gains))
        selected.append(best)
        avail[best] = False
        if len(selected) < count:
            state.update(best, None)
        if clock.progress.due():
            clock.progress.tick(len(selected) / count)
    picked = np.array(selected, dtype=int)
    if clock.progress.active:
        clock.progress.offer(-prob.value(picked), picked)
    return picked


# ============================================================== auto: restarts
def _pool(prob: WorkProblem, sel: np.ndarray, z: np.ndarray | None, count: int) -> np.ndarray:
    """Candidates the restarts search over (sorted): the selection, the relaxation's support
    (at most k = :data:`POOL_EXTRA` + 4M of the largest z > 1e-6) and the k best adders."""
    N = prob.U.shape[0]
    k = min(N, POOL_EXTRA + 4 * count)
    keep = np.zeros(N, dtype=bool)
    keep[sel] = True
    if z is not None:
        top = np.argpartition(-z, k - 1)[:k] if k < N else np.arange(N)
        keep[top[z[top] > 1e-6]] = True
    g = IState(prob, sel).add_gains()
    g[sel] = -np.inf
    keep[np.argpartition(-g, k - 1)[:k] if k < N else np.arange(N)] = True
    return np.flatnonzero(keep)


def _restarts(
    prob: WorkProblem,
    sel: np.ndarray,
    n_fixed: int,
    count: int,
    restarts: int,
    clock: Clock,
    rng: np.random.Generator,
    z: np.ndarray | None,
) -> tuple[np.ndarray, int, int]:
    """Seeded restarts from the best selection, each polished by exchange; keep improvements.

    Odd restarts (all without z) drop a random 20 % of the free poses (at least 2) and refill
    greedily without them; even ones draw a start by randomized rounding of z (the free poses
    with the largest ``ln z_i + Gumbel noise``: a sample without replacement ∝ z). (Uniformly
    random starts were tried without z: each needs about M swaps, 3× a perturbation's.)
    """
    best = np.array(sel, dtype=int)
    best_value = prob.value(best)
    N = prob.U.shape[0]
    n_free = count - n_fixed
    done = swaps = 0
    if n_free < 1 or N <= count:
        return best, 0, 0
    fixed = best[:n_fixed]
    free_idx = np.setdiff1d(np.arange(N), fixed)
    for k in range(restarts):
        if clock.over():
            break
        clock.progress.tick(k / restarts)
        if z is not None and k % 2 == 0:
            key = np.log(np.maximum(z[free_idx], 1e-300)) + rng.gumbel(size=free_idx.size)
            start = np.concatenate([fixed, free_idx[np.argsort(-key, kind="stable")[:n_free]]])
        else:
            m = min(max(2, int(round(0.2 * n_free))), n_free)
            drop = rng.choice(n_free, size=m, replace=False) + n_fixed
            banned = np.zeros(N, dtype=bool)
            banned[best[drop]] = True
            start = greedy_i(prob, count, np.delete(best, drop), clock, banned=banned)
        res = exchange_i(prob, start, n_fixed, clock)
        done += 1
        swaps += res.swaps
        if res.value < best_value - prob.tolerance(best_value):
            best, best_value = res.selected, res.value
    return best, done, swaps


def round_largest(z: np.ndarray, count: int, required: np.ndarray) -> np.ndarray:
    """The required indices, then the (count − |required|) free ones with the largest z."""
    free = np.ones(z.size, dtype=bool)
    free[required] = False
    idx = np.flatnonzero(free)
    top = idx[np.argsort(-z[idx], kind="stable")[: count - required.size]]
    return np.concatenate([np.asarray(required, dtype=int), top])


# ============================================================== the public function
@blas_single_threaded
def select_i(
    U: np.ndarray,
    W: np.ndarray | None,
    count: int,
    *,
    criterion: str = "I",
    prior: np.ndarray | None = None,
    method: str = "auto",
    required: np.ndarray | None = None,
    time_limit_s: float | None = None,
    seed: int | None = None,
    restarts: int | None = None,
    z: np.ndarray | None = None,
    progress: Reporter | None = None,
) -> ISelection:
    """Choose ``count`` candidates minimizing the predicted work-pose variance (I2).

    Parameters
    ----------
    U : array (N, r, L), whitened candidate blocks (zero-padded rows).
    W : array (L, L), the work matrix (:func:`core.task_space.work_matrix`), mm² per unit²
        (D: optional, only to report the variance).
    count : M, poses to select (required ones included).
    criterion : ``"I"`` (min tr(W X⁻¹)) or ``"D"`` (max ln det X: the next best poses for D
        when a prior is given; without one, :func:`core.selection.select_poses` is the faster
        D).
    prior : X0 (L, L), information of poses already measured (default 0).
    method : ``"auto"``, ``"greedy"`` or ``"exchange"`` (greedy, then exchange).
    required : candidate indices that must be selected.
    time_limit_s : wall-clock limit; on it the best selection so far is returned
        (status ``"time_limit"``; the first ``count`` picks are always completed).
    seed : seed of the restarts (same seed, same result).
    restarts : perturbation restarts of ``auto`` (default :data:`DEFAULT_RESTARTS`).
    z : relaxed weights (N,) of :func:`core.i_bound.i_bound`, used by ``auto`` for a rounded
        start, randomized roundings and the restarts' pool.
    progress : where the phases report (:class:`core.progress.Reporter`; values offered are
        −f: −tr(W X⁻¹) for I, ln det X for D).

    Raises
    ------
    SelectionError
        method, count, required or restarts out of range; the candidates and the prior do not
        identify the parameters.
    """
    clock = Clock(time_limit_s, progress)
    reporter = clock.progress
    if criterion not in ("I", "D"):
        raise SelectionError(f"expected 'I' or 'D', got {criterion!r}", field="criterion")
    if criterion == "I" and W is None:
        raise SelectionError("criterion I needs the work matrix", field="work")
    if method not in METHODS:
        raise SelectionError(f"expected one of {list(METHODS)}, got {method!r}", field="method")
    U = np.asarray(U, dtype=float)
    N, r, L = U.shape
    req = np.zeros(0, dtype=int) if required is None else np.asarray(required, dtype=int)
    if (
        isinstance(count, bool)
        or not isinstance(count, int | np.integer)
        or not (max(1, req.size) <= count <= N)
    ):
        raise SelectionError(
            f"expected an integer from {max(1, req.size)} to {N} (the candidates), got {count!r}",
            field="count",
        )
    if restarts is None:
        restarts = DEFAULT_RESTARTS
    if isinstance(restarts, bool) or not isinstance(restarts, int) or restarts < 0:
        raise SelectionError(f"expected a non-negative integer, got {restarts!r}", field="restarts")
    W_arr = None if W is None else np.asarray(W, dtype=float)
    prob = WorkProblem.of(U, W_arr, prior, int(count), criterion)
    rng = np.random.default_rng(seed)
    swaps = n_restarts = 0
    status: Status = "converged"
    reporter.enter("greedy", 0.0)
    sel = greedy_i(prob, count, req, clock)
    greedy_value = _variance(U, W_arr, prior, sel)
    if method != "greedy":
        reporter.enter("exchange")
        res = exchange_i(prob, sel, req.size, clock)
        swaps += res.swaps
        status = res.status
        sel = res.selected
    if method == "auto":
        value = prob.value(sel)
        if z is not None and not clock.over():
            start = round_largest(np.asarray(z, dtype=float), count, req)
            if set(start.tolist()) != set(sel.tolist()):
                reporter.enter("guided")
                guided = exchange_i(prob, start, req.size, clock)
                swaps += guided.swaps
                if guided.value < value - prob.tolerance(value):
                    sel, value = guided.selected, guided.value
        pool = _pool(prob, sel, z, count)
        sub = prob.subset(pool)
        where = np.full(N, -1)
        where[pool] = np.arange(pool.size)
        reporter.enter("restarts", 0.0)
        reporter.index_map = pool  # the restarts search the pool: report in all candidates
        sel_sub, n_restarts, s = _restarts(
            sub, where[sel], req.size, count, restarts, clock, rng, None if z is None else z[pool]
        )
        reporter.index_map = None
        swaps += s
        sel = pool[sel_sub]
        if pool.size < N and not clock.over():
            reporter.enter("polish")
            final = exchange_i(prob, sel, req.size, clock)
            swaps += final.swaps
            sel = final.selected
    if clock.hit:
        status = "time_limit"
    req_set = set(req.tolist())
    sel = np.concatenate([req, np.array([i for i in sel if i not in req_set], dtype=int)])
    variance = _variance(U, W_arr, prior, sel)
    X = (0.0 if prior is None else np.asarray(prior, float)) + _gram(U, sel)
    sign, logdet = np.linalg.slogdet((X + X.T) * 0.5)
    warnings: tuple[str, ...] = ()
    if sign <= 0 or (criterion == "I" and not math.isfinite(variance)):
        warnings = (
            "the selected poses (with the measured ones) do not identify every parameter; the "
            "predicted figure is infinite",
        )
    return ISelection(
        selected=sel,
        variance_mm2=variance,
        logdet=float(logdet) if sign > 0 else -math.inf,
        greedy_variance_mm2=greedy_value,
        method=method,
        restarts=n_restarts,
        status=status,
        message=_MESSAGES[status],
        iterations=swaps,
        elapsed_s=clock.elapsed(),
        warnings=warnings,
    )


def _gram(U: np.ndarray, sel: np.ndarray) -> np.ndarray:
    rows = U[np.asarray(sel, dtype=int)].reshape(-1, U.shape[2])
    return rows.T @ rows


def _variance(
    U: np.ndarray, W: np.ndarray | None, prior: np.ndarray | None, sel: np.ndarray
) -> float:
    """``tr(W X_S⁻¹)`` in the caller's units (nan without W)."""
    if W is None:
        return math.nan
    X = (0.0 if prior is None else np.asarray(prior, float)) + _gram(U, sel)
    return trace_w_inv(W, X)


_MESSAGES = {
    "converged": "no single swap improves the selection (1-exchange local optimum)",
    "time_limit": "stopped at the time limit; the best selection so far is returned",
    "iteration_limit": "stopped at the swap cap; the best selection so far is returned",
}
