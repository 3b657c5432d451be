"""The fewest poses that reach a target accuracy where the robot works, with a certified floor.

Given a target RMS τ (mm) over the work poses, find the smallest count M whose I-optimal
selection predicts ``tr(W X_S⁻¹) ≤ τ²`` (:mod:`core.i_optimal`), and a certified lower bound
M_lo on every count that can: the relaxation optimum ``v(M) = min_z tr(W X(z)⁻¹)`` is
non-increasing in M (a feasible z for M is dominated by one for M + 1) and bounds every
selection of M poses from below, so a certified bound (B1) ``> τ²`` at one count m proves that
no selection of m or fewer poses reaches τ: ``M_lo = m + 1`` for the largest such m found by
bisection (:mod:`core.i_bound`).

The count itself: the greedy path (nested selections, one pick at a time) gives a first count
that reaches τ; counts from M_lo upward are then tried with a search at that count (``exchange``
from the greedy prefix, or ``auto``) by galloping steps and a final bisection.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from core.blas import blas_single_threaded
from core.errors import SelectionError
from core.i_bound import RelaxationBound, relaxation_bound
from core.i_optimal import select_i
from core.i_state import IState, WorkProblem, trace_w_inv
from core.relaxation import project_capped_simplex
from core.vocabulary import Outcome

#: Time cap (s) of each bisection step's relaxation (a decided step ends much sooner).
BOUND_STEP_TIME_S = 3.0
METHODS = ("exchange", "auto")


@dataclass(frozen=True, kw_only=True)
class FewestPoses(Outcome):
    """The fewest poses found to reach a target, and the certified floor on that count.

    Attributes
    ----------
    count : poses selected (required ones included).
    count_lower : certified: no selection of fewer than this many poses reaches the target.
    selected : int array (count,), candidate indices (required first).
    variance_mm2 : ``tr(W X_S⁻¹)`` of the selection (≤ target²).
    target_mm2 : target² (mm²).
    best_mm2 : the variance with every candidate measured (the best any count can reach).
    certificate : the bound that proved ``count_lower`` (at ``count_lower − 1``), or None when
        the floor is the trivial one (the required poses alone do not reach the target).
    """

    count: int
    count_lower: int
    selected: np.ndarray
    variance_mm2: float
    target_mm2: float
    best_mm2: float
    certificate: RelaxationBound | None


def check_target(target_rms_mm: object, field: str = "target_rms_mm") -> float:
    """A positive finite target RMS (mm), else :class:`SelectionError` naming ``field``."""
    try:
        value = float(target_rms_mm)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise SelectionError(
            f"expected a positive number (mm), got {target_rms_mm!r}", field
        ) from None
    if isinstance(target_rms_mm, bool) or not math.isfinite(value) or value <= 0:
        raise SelectionError(f"expected a positive number (mm), got {target_rms_mm!r}", field)
    return value


@blas_single_threaded
def fewest_poses(
    U: np.ndarray,
    W: np.ndarray,
    target_rms_mm: float,
    *,
    prior: np.ndarray | None = None,
    required: np.ndarray | None = None,
    method: str = "auto",
    seed: int | None = None,
    field: str = "target_rms_mm",
) -> FewestPoses:
    """The smallest count whose selection predicts ≤ ``target_rms_mm`` over the work poses.

    Parameters
    ----------
    U : array (N, r, L), whitened candidate blocks.
    W : array (L, L), the work matrix (mm² per parameter unit²).
    target_rms_mm : τ > 0, mm.
    prior : X0 (L, L) of poses already measured (default 0).
    required : candidate indices that must be selected.
    method : the search at each count tried: ``"auto"`` (:func:`core.i_optimal.select_i`'s
        auto with restarts, guided by the relaxed weights of the nearest count the bisection
        solved) or ``"exchange"`` (greedy + exchange, faster).
    seed : seed of ``auto``'s restarts.
    field : the request field named in errors.

    Raises
    ------
    SelectionError
        (``field``) the target is not a positive number, or even every candidate (with the
        prior) predicts more than it — the message gives the best achievable figure.
    """
    start = time.perf_counter()
    target = check_target(target_rms_mm, field)
    T = target * target
    if method not in METHODS:
        raise SelectionError(f"expected one of {list(METHODS)}, got {method!r}", field="method")
    U = np.asarray(U, dtype=float)
    N, r, L = U.shape
    req = np.zeros(0, dtype=int) if required is None else np.asarray(required, dtype=int)
    X0 = np.zeros((L, L)) if prior is None else np.asarray(prior, dtype=float)
    flat = U.reshape(-1, L)
    best = trace_w_inv(W, X0 + flat.T @ flat)
    if not best <= T:
        shown = (
            f"{math.sqrt(best):.4g} mm"
            if math.isfinite(best)
            else "∞ (the candidates do not identify the parameters)"
        )
        raise SelectionError(
            f"{target:g} mm cannot be reached: even all {N} candidates predict {shown} over the "
            "work poses; raise the target, add candidates or measure more rows per pose",
            field=field,
        )
    rows = U[req].reshape(-1, L)
    if trace_w_inv(W, X0 + rows.T @ rows) <= T:  # the required (and measured) poses suffice
        return _result(req, req.size, req.size, W, X0, U, T, best, None, 0, start)
    path = _greedy_path(U, W, X0, req, T)
    m_greedy = path.size
    # Certified floor: largest m with bound(m) > T, by bisection in [|req|, m_greedy).
    lo, hi = req.size, m_greedy  # lo: certified unreachable (or trivially), hi: reachable
    certificate = None
    z_warm = None
    zs: dict[int, np.ndarray] = {}  # relaxed weights by count, to guide the searches
    while hi - lo > 1:
        mid = (lo + hi) // 2
        b = relaxation_bound(
            U,
            mid,
            W=W,
            prior=X0,
            required=req,
            time_limit_s=BOUND_STEP_TIME_S,
            z0=None if z_warm is None else z_warm * (mid / z_warm.sum()),
            target=T,
        )
        z_warm = b.z
        zs[mid] = b.z
        if b.bound > T:
            lo, certificate = mid, b
        else:
            hi = mid
    count_lower = lo + 1
    # The count: try counts from the floor upward (galloping, then bisection).
    best_sel, best_count, tries = path, m_greedy, 0

    def reaches(m: int) -> np.ndarray | None:
        nonlocal tries
        tries += 1
        if method == "auto":
            z = None
            if zs:  # the nearest count's relaxed weights, rescaled to m
                near = min(zs, key=lambda k: abs(k - m))
                z = project_capped_simplex(zs[near] * (m / near), float(m))
            sel = select_i(U, W, m, prior=X0, required=req, seed=seed, z=z).selected
        else:
            sel = select_i(U, W, m, prior=X0, required=req, method="exchange").selected
        rows = U[sel].reshape(-1, L)
        return sel if trace_w_inv(W, X0 + rows.T @ rows) <= T else None

    fail, step, m = count_lower - 1, 1, count_lower
    while m < best_count:
        sel = reaches(m)
        if sel is not None:
            best_sel, best_count = sel, m
            break
        fail, m, step = m, min(m + step, best_count), step * 2
    while best_count - fail > 1:  # bisection between a failed and a reached count
        mid = (fail + best_count) // 2
        sel = reaches(mid)
        if sel is not None:
            best_sel, best_count = sel, mid
        else:
            fail = mid
    return _result(best_sel, best_count, count_lower, W, X0, U, T, best, certificate, tries, start)


def _greedy_path(
    U: np.ndarray, W: np.ndarray, X0: np.ndarray, req: np.ndarray, T: float
) -> np.ndarray:
    """Greedy picks (required first) until the exact variance is ≤ T; the nested selection."""
    N = U.shape[0]
    prob = WorkProblem.of(U, W, X0, max(req.size, 1))
    selected = [int(i) for i in req]
    avail = np.ones(N, dtype=bool)
    avail[selected] = False
    state = IState(prob, np.array(selected, dtype=int))
    while len(selected) < N:
        best = int(np.argmax(np.where(avail, state.add_gains(), -np.inf)))
        selected.append(best)
        avail[best] = False
        state.update(best, None)
        # δI only lowers f: the regularized value reaching T is necessary for the exact one
        if state.f <= T and prob.value(np.array(selected), regularized=False) <= T:
            break
    return np.array(selected, dtype=int)


def _result(
    sel: np.ndarray,
    count: int,
    count_lower: int,
    W: np.ndarray,
    X0: np.ndarray,
    U: np.ndarray,
    T: float,
    best: float,
    certificate: RelaxationBound | None,
    tries: int,
    start: float,
) -> FewestPoses:
    rows = U[np.asarray(sel, dtype=int)].reshape(-1, U.shape[2])
    return FewestPoses(
        count=int(count),
        count_lower=int(count_lower),
        selected=np.asarray(sel, dtype=int),
        variance_mm2=trace_w_inv(W, X0 + rows.T @ rows),
        target_mm2=T,
        best_mm2=best,
        certificate=certificate,
        status="converged",
        message=(
            f"{count} poses reach the target; no selection of fewer than {count_lower} can "
            "(certified by the relaxation)"
        ),
        iterations=tries,
        elapsed_s=time.perf_counter() - start,
    )
