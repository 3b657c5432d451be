"""Convex relaxation of pose selection and its certified bounds (Joshi & Boyd 2009).

Selecting M of N candidates with information blocks ``A_i = U_iᵀU_i`` relaxes to

    maximize  ln det X(z),  X(z) = Σ z_i A_i,   subject to  Σ z_i = M, 0 ≤ z_i ≤ 1,
    z_i = 1 for the required candidates,

whose optimum is an upper bound on ln det X_S of every exact selection S (the z of S is
feasible). Two solvers:

* ``conic``: cvxpy + Clarabel (exponential and PSD cones), for small N. All statuses of the
  solver are mapped in one place, :func:`solve_conic`.
* ``frank_wolfe`` (first-order, any N): spectral projected gradient ascent (Barzilai–Borwein
  steps, non-monotone Armijo search, projection onto the capped simplex by bisection) on a
  working set of candidates, certified at full-gradient checkpoints by the Frank–Wolfe duality
  bound below. (Plain Frank–Wolfe steps move one vertex of the capped simplex at a time and
  converge as O(1/k); projected gradient reaches a gap of 1e-3 in a few hundred iterations.)

Certificates never trust a solver's objective value. For any X ≻ 0 (e.g. X(z) at the solver's
final z), Fenchel's inequality ``ln det Y ≤ −ln det W − L + tr(WY)`` with ``W = t X⁻¹`` and
``tr(W X_S) ≤ t·S``, ``S = Σ_req g_i + (sum of the M − |req| largest free g_i)``,
``g_i = tr(X⁻¹A_i)``, optimized over t > 0, gives

    ln det X_S ≤ B(X) = ln det X + L ln(S / L)                                 (1)

for every feasible selection S. Since ``Σ z_i g_i = L`` and ``ln x ≤ x − 1``, (1) is never above
the Frank–Wolfe gap bound ``ln det X + S − Σ z_i g_i``, and both equal the optimum at the
optimum. Analogous bounds for the other criteria (any W ⪰ 0):

* E: ``λ_min(X_S) ≤ tr(Z X_S) ≤ S(Z)`` for Z ⪰ 0, tr Z = 1 (Z from the conic dual, or vvᵀ);
* A: ``tr(X_S⁻¹) ≥ tr(W^{1/2})² / S(W)`` from ``tr(Y⁻¹) + s·tr(WY) ≥ 2√s tr(W^{1/2})``; with
  ``W = X⁻²`` this is ``tr(X⁻¹)² / S(X⁻²)``.

Everything here works on blocks U (N, r, L); :mod:`core.selection` supplies them.
"""

from __future__ import annotations

import math
import time
import warnings as warnings_module
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg

#: Default largest N solved by the conic method when ``method="auto"``.
CONIC_MAX_N = 200
#: Options the conic adapter passes to Clarabel; anything else is rejected by name.
CLARABEL_OPTIONS = ("max_iter", "time_limit", "tol_gap_abs", "tol_gap_rel", "tol_feas", "verbose")
#: Default stopping rule of the first-order method: bound − value ≤ this × L.
FIRST_ORDER_GAP = 4e-5
#: Default time cap (s) of the first-order method when no time limit is given.
FIRST_ORDER_TIME_S = 8.0
#: First-order iterations between full-gradient checkpoints (certificate, new working set).
FULL_EVERY = 15
#: Candidates with the largest gradients added to the working set (beyond z > 0 and 2M).
WORKING_EXTRA = 256


class RelaxationError(RuntimeError):
    """The conic solver failed (no usable solution); the message carries a hint."""


@dataclass(frozen=True)
class RelaxationResult:
    """Result of a relaxation solve (work coordinates of the blocks given).

    Attributes
    ----------
    z : array (N,), the final relaxed weights (feasible up to rounding).
    logdet_upper : certified bound (1) on ln det X_S of every selection (D); for E and A the
        bound (1) at the same z.
    relaxed_logdet : ln det X(z).
    method : ``"conic"`` or ``"frank_wolfe"``.
    status : ``"converged"``, ``"inaccurate"`` (conic, solved to reduced accuracy),
        ``"time_limit"`` or ``"iteration_limit"``.
    iterations : solver iterations.
    elapsed_s : seconds.
    warnings : notes (e.g. an inaccurate solve).
    criterion : ``"D"``, ``"E"`` or ``"A"``.
    criterion_bound : E: upper bound on λ_min(X_S); A: lower bound on tr(X_S⁻¹); D: None.
    """

    z: np.ndarray
    logdet_upper: float
    relaxed_logdet: float
    method: str
    status: str
    iterations: int
    elapsed_s: float
    warnings: tuple[str, ...] = field(default=())
    criterion: str = "D"
    criterion_bound: float | None = None


# ============================================================== certificates
def _top_sum(values: np.ndarray, count: int, required: np.ndarray) -> float:
    """Σ over required + the (count − |required|) largest of the others."""
    free = np.ones(values.size, dtype=bool)
    free[required] = False
    k = count - required.size
    rest = values[free]
    top = 0.0
    if k > 0:
        top = float(np.sum(np.partition(rest, rest.size - k)[rest.size - k :]))
    return float(np.sum(values[required])) + top


def block_traces(U: np.ndarray, W: np.ndarray) -> np.ndarray:
    """``tr(W A_i) = tr(U_i W U_iᵀ)`` for every block, shape (N,)."""
    N, r, L = U.shape
    flat = U.reshape(-1, L)
    return np.sum((flat @ W) * flat, axis=1).reshape(N, r).sum(axis=1)


def d_bound(U: np.ndarray, X: np.ndarray, count: int, required: np.ndarray) -> float:
    """Certified upper bound (1) on ln det X_S over selections of ``count`` with ``required``.

    Valid for any symmetric positive definite X (L × L); tight at the relaxation's optimum.
    Returns +inf when X is not positive definite.
    """
    L = X.shape[0]
    try:
        c = scipy.linalg.cho_factor(X, lower=True, check_finite=False)
    except np.linalg.LinAlgError:
        return math.inf
    logdet = 2.0 * float(np.sum(np.log(np.diag(c[0]))))
    Xinv = scipy.linalg.cho_solve(c, np.eye(L), check_finite=False)
    S = _top_sum(block_traces(U, Xinv), count, np.asarray(required, dtype=int))
    return logdet + L * math.log(S / L) if S > 0 else math.inf


def e_bound(U: np.ndarray, Z: np.ndarray, count: int, required: np.ndarray) -> float:
    """Upper bound on λ_min(X_S) from any PSD Z: ``S(Z / tr Z)`` (projected onto PSD first)."""
    w, v = np.linalg.eigh((Z + Z.T) * 0.5)
    w = np.clip(w, 0.0, None)
    if w.sum() <= 0:
        return math.inf
    Zp = (v * (w / w.sum())) @ v.T
    return _top_sum(block_traces(U, Zp), count, np.asarray(required, dtype=int))


def a_bound(U: np.ndarray, X: np.ndarray, count: int, required: np.ndarray) -> float:
    """Lower bound on tr(X_S⁻¹) from any X ≻ 0: ``tr(X⁻¹)² / S(X⁻²)``; 0 if X is singular."""
    try:
        c = scipy.linalg.cho_factor(X, lower=True, check_finite=False)
    except np.linalg.LinAlgError:
        return 0.0
    Xinv = scipy.linalg.cho_solve(c, np.eye(X.shape[0]), check_finite=False)
    S = _top_sum(block_traces(U, Xinv @ Xinv), count, np.asarray(required, dtype=int))
    return float(np.trace(Xinv)) ** 2 / S if S > 0 else 0.0


# ============================================================== first-order solver
def project_capped_simplex(y: np.ndarray, total: float, iterations: int = 100) -> np.ndarray:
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
        if hi - lo <= 1e-15 * max(1.0, abs(tau)):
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
    required: Sequence[int] = (),
    z0: np.ndarray | None = None,
    time_limit_s: float | None = None,
    max_iter: int = 5000,
    gap_tol: float | None = None,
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
    time_limit_s : wall-clock cap (default :data:`FIRST_ORDER_TIME_S`).
    max_iter : iteration cap.
    gap_tol : stop when ``min bound − ln det X(z) ≤ gap_tol`` (default ``FIRST_ORDER_GAP · L``).

    Returns
    -------
    RelaxationResult with ``method="frank_wolfe"`` (the certificate is the Frank–Wolfe duality
    bound, tightened as in (1)); ``logdet_upper`` is the smallest bound over the checkpoints.
    """
    start = time.perf_counter()
    N, r, L = U.shape
    limit = FIRST_ORDER_TIME_S if time_limit_s is None else max(0.0, time_limit_s)
    gap_tol = FIRST_ORDER_GAP * L if gap_tol is None else gap_tol
    required = np.asarray(required, dtype=int)
    fixed = np.zeros(N, dtype=bool)
    fixed[required] = True
    free_idx = np.flatnonzero(~fixed)
    m_free = float(count - required.size)
    flat = U.reshape(-1, L)
    uniform = np.ones(N)
    uniform[free_idx] = m_free / max(free_idx.size, 1)
    if z0 is None:
        z = uniform.copy()
    else:
        z = np.ones(N)
        z[free_idx] = project_capped_simplex(np.asarray(z0, dtype=float)[free_idx], m_free)
    f, g_full = _value_grad(flat, r, z)
    if g_full is None:  # the start is singular: fall back to the uniform point
        z = uniform.copy()
        f, g_full = _value_grad(flat, r, z)
        if g_full is None:
            raise RelaxationError(
                "relaxation: the candidates do not identify the parameters (Σ A_i singular)"
            )

    def certify(f: float, g: np.ndarray) -> float:
        S = _top_sum(g, count, required)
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
            if slope <= 1e-15 * max(1.0, abs(f)):
                break
            ref = max(history[-10:])
            lam = 1.0
            while True:
                z_try = z.copy()
                z_try[work] += lam * d
                f_try = _value(flat, r, z_try)
                if f_try >= ref + 1e-4 * lam * slope or lam < 1e-10:
                    break
                lam *= 0.5
            if not math.isfinite(f_try):
                break
            f_new, g_new = _value_grad(flat, r, z_try, work)
            s_, y_ = z_try[work] - z[work], g_new - g
            sy = float(s_ @ y_)
            alpha = float(s_ @ s_) / -sy if sy < 0 else alpha * 4.0
            alpha = min(max(alpha, 1e-10), 1e10)
            z, f, g = z_try, f_new, g_new
            history.append(f)
            if it >= max_iter or time.perf_counter() - start >= limit:
                break
        f, g_full = _value_grad(flat, r, z)
        best_bound = min(best_bound, certify(f, g_full))
        if f > best_f:
            best_z, best_f = z.copy(), f
    return RelaxationResult(
        z=best_z,
        logdet_upper=best_bound,
        relaxed_logdet=best_f,
        method="frank_wolfe",
        status=status,
        iterations=it,
        elapsed_s=time.perf_counter() - start,
    )


# ============================================================== conic solver (cvxpy + Clarabel)
def solve_conic(
    problem: object, time_limit_s: float | None = None, options: Mapping[str, object] | None = None
) -> tuple[str, tuple[str, ...]]:
    """Solve a cvxpy problem with Clarabel; the one place where solver statuses map to ours.

    Returns ``(status, warnings)`` with status ``"converged"`` (optimal), ``"inaccurate"``
    (optimal to reduced accuracy, or insufficient progress with a usable point: a warning) or
    ``"time_limit"`` / ``"iteration_limit"`` (solver limits, with a usable point).

    Raises
    ------
    ValueError : an option not in :data:`CLARABEL_OPTIONS` (named).
    RelaxationError : infeasible, unbounded, numerical failure, or no usable point.
    """
    import cvxpy as cp

    opts = dict(options or {})
    unknown = sorted(set(opts) - set(CLARABEL_OPTIONS))
    if unknown:
        raise ValueError(
            f"options: unknown Clarabel option {unknown[0]!r}; expected one of "
            f"{list(CLARABEL_OPTIONS)}"
        )
    if time_limit_s is not None:
        opts["time_limit"] = max(float(time_limit_s), 1e-3)
    opts.setdefault("verbose", False)
    try:
        with warnings_module.catch_warnings(record=True) as caught:
            warnings_module.simplefilter("always")
            problem.solve(solver=cp.CLARABEL, accept_unknown=True, **opts)
    except cp.error.SolverError as exc:
        raise RelaxationError(
            f"relaxation: Clarabel failed ({exc}); hint: use the first-order method "
            "(large N), or check that the candidates identify the parameters"
        ) from exc
    status = problem.status
    warnings: tuple[str, ...] = ()
    noted = tuple(f"relaxation: cvxpy: {w.message}" for w in caught)
    if status == cp.OPTIMAL:
        ours = "converged"
    elif status == cp.OPTIMAL_INACCURATE:
        ours = "inaccurate"
        warnings = (
            "relaxation: Clarabel solved to reduced accuracy (the bound is still certified)",
        )
    elif status == cp.USER_LIMIT:
        stats = problem.solver_stats
        extra = getattr(stats, "extra_stats", None)
        text = str(getattr(extra, "status", "")) if extra is not None else ""
        ours = "time_limit" if "Time" in text or time_limit_s is not None else "iteration_limit"
        warnings = (f"relaxation: Clarabel stopped at its {ours.replace('_', ' ')}",)
    elif status in (cp.INFEASIBLE, cp.INFEASIBLE_INACCURATE):
        raise RelaxationError(
            "relaxation: infeasible (check count against the candidates and required poses)"
        )
    elif status in (cp.UNBOUNDED, cp.UNBOUNDED_INACCURATE):
        raise RelaxationError("relaxation: unbounded (the blocks are not positive semidefinite?)")
    else:
        raise RelaxationError(f"relaxation: Clarabel returned status {status!r}")
    return ours, warnings + tuple(n for n in noted if ours == "converged")


def _conic_problem(
    Uw: np.ndarray, count: int, required: np.ndarray, criterion: str, Q: np.ndarray
) -> tuple:
    """The cvxpy problem on whitened blocks Uw (X = C X̃ Cᵀ, Q = C⁻¹C⁻ᵀ / tr(C⁻¹C⁻ᵀ)).

    D: max ln det X̃ (= ln det X − const). E: max t s.t. X̃ ⪰ t·Q (⇔ X ⪰ t' I). A: min
    ``tr(Gᵀ X̃⁻¹ G)`` with ``GGᵀ = Q`` (∝ tr X⁻¹). Whitening keeps Clarabel's cones well scaled
    when the parameters mix mm and rad.
    """
    import cvxpy as cp

    N, r, L = Uw.shape
    A = np.einsum("nri,nrj->nij", Uw, Uw).reshape(N, L * L)
    z = cp.Variable(N)
    Xe = cp.reshape(A.T @ z, (L, L), order="F")
    X = (Xe + Xe.T) / 2
    cons = [cp.sum(z) == count, z >= 0, z <= 1]
    if required.size:
        cons.append(z[required] == 1)
    psd = None
    if criterion == "D":
        objective = cp.Maximize(cp.log_det(X))
    elif criterion == "E":
        t = cp.Variable()
        psd = X - t * Q >> 0
        cons.append(psd)
        objective = cp.Maximize(t)
    elif criterion == "A":
        G = np.linalg.cholesky(Q)
        objective = cp.Minimize(cp.matrix_frac(G, X))
    else:
        raise ValueError(f"criterion: expected 'D', 'E' or 'A', got {criterion!r}")
    return cp.Problem(objective, cons), z, psd


def relax_conic(
    U: np.ndarray,
    count: int,
    required: Sequence[int] = (),
    criterion: str = "D",
    time_limit_s: float | None = None,
    options: Mapping[str, object] | None = None,
) -> RelaxationResult:
    """The relaxation for ``criterion`` by cvxpy + Clarabel, with certified bounds at its z.

    The problem is solved in whitened coordinates (:func:`whiten`); the bounds are recomputed in
    U's coordinates from the solver's point (clipped to [0, 1]): (1) for logdet, for E the
    better of the PSD dual (mapped back, ``Z = C⁻ᵀZ̃C⁻¹``) and ``vvᵀ`` (v: eigenvector of
    λ_min X(z)), for A ``tr(X⁻¹)²/S(X⁻²)`` — so an inaccurate solve gives a looser, never an
    invalid, bound.
    """
    start = time.perf_counter()
    N, r, L = U.shape
    required = np.asarray(required, dtype=int)
    Uw, _, C = _whiten_with_factor(U, count)
    Cinv = scipy.linalg.solve_triangular(C, np.eye(L), lower=True)
    Q = Cinv @ Cinv.T
    Q = (Q + Q.T) / (2.0 * np.trace(Q))
    problem, zvar, psd = _conic_problem(Uw, count, required, criterion, Q)
    status, warnings = solve_conic(problem, time_limit_s, options)
    if zvar.value is None:
        raise RelaxationError("relaxation: Clarabel returned no point; hint: use the first-order")
    z = np.clip(np.asarray(zvar.value, dtype=float), 0.0, 1.0)
    z[required] = 1.0
    X = np.einsum("n,nri,nrj->ij", z, U, U)
    X = (X + X.T) * 0.5
    sign, relaxed = np.linalg.slogdet(X)
    relaxed = float(relaxed) if sign > 0 else -math.inf
    upper = d_bound(U, X, count, required)
    crit_bound = None
    if criterion == "E":
        w, v = np.linalg.eigh(X)
        crit_bound = e_bound(U, np.outer(v[:, 0], v[:, 0]), count, required)
        if psd is not None and psd.dual_value is not None:
            Z = Cinv.T @ np.asarray(psd.dual_value) @ Cinv
            crit_bound = min(crit_bound, e_bound(U, Z, count, required))
    elif criterion == "A":
        crit_bound = a_bound(U, X, count, required)
    iterations = int(getattr(problem.solver_stats, "num_iters", 0) or 0)
    return RelaxationResult(
        z=z,
        logdet_upper=upper,
        relaxed_logdet=relaxed,
        method="conic",
        status=status,
        iterations=iterations,
        elapsed_s=time.perf_counter() - start,
        warnings=warnings,
        criterion=criterion,
        criterion_bound=crit_bound,
    )


# ============================================================== glue for core.selection
def _whiten_with_factor(U: np.ndarray, count: int) -> tuple[np.ndarray, float, np.ndarray]:
    N, r, L = U.shape
    flat = U.reshape(-1, L)
    total = (flat.T @ flat) * (count / N)
    try:
        C = np.linalg.cholesky((total + total.T) * 0.5)
    except np.linalg.LinAlgError:
        raise RelaxationError(
            "relaxation: the candidates do not identify the parameters (Σ A_i singular)"
        ) from None
    Cinv_t = scipy.linalg.solve_triangular(C, np.eye(L), lower=True).T
    return U @ Cinv_t, float(2.0 * np.sum(np.log(np.diag(C)))), C


def whiten(U: np.ndarray, count: int) -> tuple[np.ndarray, float]:
    """``U_i C⁻ᵀ`` with ``CCᵀ = (M/N) Σ A_i``, and ``2 ln det C`` (ln det X = work + shift)."""
    Uw, shift, _ = _whiten_with_factor(U, count)
    return Uw, shift


def relaxation(
    U: np.ndarray,
    count: int,
    required: np.ndarray,
    criterion: str = "D",
    method: str = "auto",
    z0: np.ndarray | None = None,
    time_limit_s: float | None = None,
) -> RelaxationResult:
    """The relaxation with the bound in U's own coordinates (whitened internally for D).

    ``method``: ``"conic"``, ``"frank_wolfe"``, or ``"auto"`` (conic when N ≤
    :data:`CONIC_MAX_N`, else first-order; E and A need the conic solve).
    """
    N, r, L = U.shape
    if method == "auto":
        method = "conic" if N <= CONIC_MAX_N or criterion != "D" else "frank_wolfe"
    if method not in ("conic", "frank_wolfe"):
        raise ValueError(f"method: expected 'auto', 'conic' or 'frank_wolfe', got {method!r}")
    Uw, shift = whiten(U, count)
    if criterion == "D" or method == "frank_wolfe":
        if method == "conic":
            res = relax_conic(Uw, count, required, "D", time_limit_s)
        else:
            res = relax_d_first_order(Uw, count, required, z0, time_limit_s)
        return RelaxationResult(
            z=res.z,
            logdet_upper=res.logdet_upper + shift,
            relaxed_logdet=res.relaxed_logdet + shift,
            method=res.method,
            status=res.status,
            iterations=res.iterations,
            elapsed_s=res.elapsed_s,
            warnings=res.warnings,
            criterion="D",
        )
    res = relax_conic(U, count, required, criterion, time_limit_s)
    return res


def round_largest(z: np.ndarray, count: int, required: np.ndarray) -> np.ndarray:
    """The required indices, then the (count − |required|) free ones with the largest z."""
    free = np.ones(z.size, dtype=bool)
    free[required] = False
    idx = np.flatnonzero(free)
    k = count - required.size
    top = idx[np.argsort(-z[idx], kind="stable")[:k]]
    return np.concatenate([np.asarray(required, dtype=int), top])
