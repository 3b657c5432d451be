"""The D relaxation by a first-order method, for any N (Joshi & Boyd 2009, eq. (1) certified).

    maximize  ln det X(z),  X(z) = Σ z_i A_i,   subject to  Σ z_i = M, 0 ≤ z_i ≤ 1,
    z_i = 1 for the required candidates.

Spectral projected gradient ascent (Barzilai–Borwein steps, non-monotone Armijo search,
projection onto the capped simplex by bisection) on a working set of candidates, certified at
full-gradient checkpoints by bound (1) of :mod:`core.relaxation.certificates` (the Frank–Wolfe
duality bound, tightened). Plain Frank–Wolfe steps move one vertex of the capped simplex at a
time and converge as O(1/k); projected gradient reaches a gap of 1e-3 in a few hundred
iterations.

The amount of work is fixed by ``max_iter`` and the gap tolerance, so the same input gives the
same answer; a time limit, when given, is only a safety cap (then ``status="time_limit"``).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import scipy.linalg

from core.relaxation.certificates import top_sum
from core.relaxation.result import RelaxationError, RelaxationResult

#: Default stopping rule: bound − value ≤ this × L.
FIRST_ORDER_GAP = 4e-5
#: Default iteration cap (deterministic: the amount of work, not the wall clock, ends a solve).
MAX_ITERATIONS = 5000
#: Iterations between full-gradient checkpoints (certificate, new working set).
FULL_EVERY = 15
#: Candidates with the largest gradients added to the working set (beyond z > 0 and 2M).
WORKING_EXTRA = 256
#: Non-monotone Armijo search: sufficient-increase factor, and how many past values it
#: compares against (Grippo–Lampariello–Lucidi).
ARMIJO = 1e-4
NONMONOTONE_MEMORY = 10
#: Smallest step fraction tried by the line search.
MIN_STEP = 1e-10
#: Safeguards of the Barzilai–Borwein step length.
BB_MIN, BB_MAX = 1e-10, 1e10
#: Relative ascent slope below which the projected direction counts as zero (stationary).
STATIONARY_SLOPE = 1e-15
#: Bisection steps and relative width of the projection onto the capped simplex.
PROJECTION_STEPS = 100
PROJECTION_RTOL = 1e-15


def project_capped_simplex(
    y: np.ndarray, total: float, iterations: int = PROJECTION_STEPS
) -> np.ndarray:
    """Euclidean projection of y onto ``{0 ≤ z ≤ 1, Σ z = total}`` (bisection on the shift τ
    of ``z = clip(y − τ, 0, 1)``, then the rounding remainder spread over interior entries)."""
    n = y.size
    if total <= 0:
        return np.zeros(n)
    if total >= n:
        return np.ones(n)
    lo, hi = float(y.min()) - 1.0, float(y.max())
    for _ in range(iterations):
        tau = 0.5 * (lo + hi)
        s = np.clip(y - tau, 0.0, 1.0).sum()
        if s > total:
            lo = tau
        else:
            hi = tau
        if hi - lo <= PROJECTION_RTOL * max(1.0, abs(tau)):
            break
    z = np.clip(y - 0.5 * (lo + hi), 0.0, 1.0)
    interior = (z > 0) & (z < 1)
    if interior.any():
        z[interior] += (total - z.sum()) / interior.sum()
        np.clip(z, 0.0, 1.0, out=z)
    return z


def _value_grad(
    flat: np.ndarray, r: int, z: np.ndarray, cols: np.ndarray | None = None
) -> tuple[float, np.ndarray | None]:
    """ln det X(z) and g_i = tr(X⁻¹A_i) for the candidates ``cols`` (default all).

    X is summed over the z > 0 only; (−inf, None) when X(z) is not positive definite.
    """
    zr = np.repeat(z, r)
    nz = zr > 0
    rows = flat[nz]
    X = (rows * zr[nz, None]).T @ rows
    try:
        c = np.linalg.cholesky((X + X.T) * 0.5)
    except np.linalg.LinAlgError:
        return -math.inf, None
    f = 2.0 * float(np.sum(np.log(np.diag(c))))
    if cols is None:
        sub = flat
    else:
        sub = flat.reshape(-1, r, flat.shape[1])[cols].reshape(-1, flat.shape[1])
    Wt = scipy.linalg.solve_triangular(c, sub.T, lower=True, check_finite=False)
    g = np.sum(Wt * Wt, axis=0).reshape(-1, r).sum(axis=1)
    return f, g


def _value(flat: np.ndarray, r: int, z: np.ndarray) -> float:
    return _value_grad(flat, r, z, np.zeros(0, dtype=int))[0]


def relax_d_first_order(
    U: np.ndarray,
    count: int,
    required: Sequence[int] | np.ndarray = (),
    z0: np.ndarray | None = None,
    time_limit_s: float | None = None,
    max_iter: int = MAX_ITERATIONS,
    gap_tol: float | None = None,
    on_bound: Callable[[float], None] | None = None,
) -> RelaxationResult:
    """D relaxation by spectral projected gradient, certified by bound (1).

    Iterates move only the free candidates of a working set (every z > 0 plus the largest
    gradients, :data:`WORKING_EXTRA` more); every :data:`FULL_EVERY` iterations the gradient of
    all N candidates gives the certificate (1) and a new working set. The certificate is valid at
    any iterate, so stopping early (time, iterations) only loosens it.

    Parameters
    ----------
    U : blocks (N, r, L); best conditioned when whitened (``(M/N) Σ A_i = I``).
    count : M.
    required : indices fixed at z = 1.
    z0 : start (default: required at 1, the rest uniform).
    time_limit_s : wall-clock safety cap (default: none; ``max_iter`` bounds the work).
    max_iter : iteration cap.
    gap_tol : stop when ``min bound − ln det X(z) ≤ gap_tol`` (default ``FIRST_ORDER_GAP · L``).
    on_bound : called with the certified bound so far (U's coordinates) at each checkpoint
        (every :data:`FULL_EVERY` iterations), e.g. to report progress.

    Returns
    -------
    RelaxationResult with ``method="first_order"``; ``logdet_upper`` is the smallest bound over
    the checkpoints.
    """
    start = time.perf_counter()
    N, r, L = U.shape
    limit = math.inf if time_limit_s is None else max(0.0, time_limit_s)
    gap_tol = FIRST_ORDER_GAP * L if gap_tol is None else gap_tol
    req = np.asarray(required, dtype=int)
    fixed = np.zeros(N, dtype=bool)
    fixed[req] = True
    free_idx = np.flatnonzero(~fixed)
    m_free = float(count - req.size)
    flat = U.reshape(-1, L)
    uniform = np.ones(N)
    uniform[free_idx] = m_free / max(free_idx.size, 1)
    if z0 is None:
        z = uniform.copy()
    else:
        z = np.ones(N)
        z[free_idx] = project_capped_simplex(np.asarray(z0, dtype=float)[free_idx], m_free)
    f, g0 = _value_grad(flat, r, z)
    if g0 is None:  # the start is singular: fall back to the uniform point
        z = uniform.copy()
        f, g0 = _value_grad(flat, r, z)
        if g0 is None:
            raise RelaxationError(
                "relaxation: the candidates do not identify the parameters (Σ A_i singular)"
            )
    g_full: Any = g0

    def certify(f: float, g: np.ndarray) -> float:
        S = top_sum(g, count, req)
        return f + L * math.log(S / L)

    best_bound = certify(f, g_full)
    best_z, best_f = z.copy(), f
    status = "iteration_limit"
    it = 0
    while it < max_iter:
        if best_bound - best_f <= gap_tol:
            status = "converged"
            break
        if time.perf_counter() - start >= limit:
            status = "time_limit"
            break
        # working set: the free candidates with z > 0 and the largest gradients
        gf = g_full[free_idx]
        extra = min(free_idx.size, WORKING_EXTRA + 2 * count)
        top = np.argpartition(-gf, extra - 1)[:extra] if extra < free_idx.size else None
        in_work = z[free_idx] > 0
        if top is not None:
            in_work[top] = True
        else:
            in_work[:] = True
        work = free_idx[in_work]
        total = m_free - float(z[free_idx[~in_work]].sum())  # = m_free (z = 0 outside)
        g = g_full[work]
        alpha = 1.0 / max(float(np.max(np.abs(g))), 1e-12)
        history = [f]
        for _ in range(FULL_EVERY):
            it += 1
            y = z[work] + alpha * g
            d = project_capped_simplex(y, total) - z[work]
            slope = float(g @ d)
            if slope <= STATIONARY_SLOPE * max(1.0, abs(f)):
                break
            ref = max(history[-NONMONOTONE_MEMORY:])
            lam = 1.0
            while True:
                z_try = z.copy()
                z_try[work] += lam * d
                f_try = _value(flat, r, z_try)
                if f_try >= ref + ARMIJO * lam * slope or lam < MIN_STEP:
                    break
                lam *= 0.5
            if not math.isfinite(f_try):
                break
            f_new, g_new = _value_grad(flat, r, z_try, work)
            if g_new is None:
                break
            s_, y_ = z_try[work] - z[work], g_new - g
            sy = float(s_ @ y_)
            alpha = float(s_ @ s_) / -sy if sy < 0 else alpha * 4.0
            alpha = min(max(alpha, BB_MIN), BB_MAX)
            z, f, g = z_try, f_new, g_new
            history.append(f)
            if it >= max_iter or time.perf_counter() - start >= limit:
                break
        f, g_next = _value_grad(flat, r, z)
        if g_next is None:
            break
        g_full = g_next
        best_bound = min(best_bound, certify(f, g_full))
        if on_bound is not None:
            on_bound(best_bound)
        if f > best_f:
            best_z, best_f = z.copy(), f
    if status == "iteration_limit" and best_bound - best_f <= gap_tol:
        status = "converged"
    messages = {
        "converged": f"bound − relaxed value ≤ {gap_tol:.3g} after {it} iterations",
        "iteration_limit": f"stopped at the iteration cap ({max_iter}); the bound is looser",
        "time_limit": f"stopped at the time limit after {it} iterations; the bound is looser",
    }
    return RelaxationResult(
        z=best_z,
        logdet_upper=best_bound,
        relaxed_logdet=best_f,
        method="first_order",
        status=status,  # type: ignore[arg-type]
        message=messages[status],
        iterations=it,
        elapsed_s=time.perf_counter() - start,
    )
