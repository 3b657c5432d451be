"""Certified bounds for task-space (I) and prior-information (D) selection, by convex relaxation.

Selecting M of N candidates (blocks ``A_i = U_iᵀU_i``) on top of prior information X0 relaxes to
weights ``0 ≤ z ≤ 1``, ``Σ z = M`` (required candidates at 1) in ``X(z) = X0 + Σ z_i A_i``:

    I:  minimize  f(z) = tr(W X(z)⁻¹)          D:  maximize  ln det X(z)

both convex problems whose optima bound every exact selection (its 0/1 z is feasible). A
solver's value is never reported as the bound: the bound is recomputed from the solver's final
point by an inequality that holds for any X ≻ 0, here X = X(z):

* I. ``f(Y) = tr(WY⁻¹)`` is convex with gradient ``−Z``, ``Z = X⁻¹WX⁻¹``, so
  ``f(Y) ≥ 2 f(X) − tr(ZY)``; f is homogeneous of degree −1, so applying this at ``X/√s`` for
  every s > 0 and maximizing over s gives ``f(Y) ≥ f(X)² / tr(ZY)``. For every selection S,
  ``tr(Z X_S) = tr(Z X0) + Σ_{i∈S} s_i ≤ S(Z)`` with ``s_i = tr(Z A_i) = ‖U_i X⁻¹W^{1/2}‖²_F`` and
  ``S(Z) = tr(Z X0) + Σ_req s_i + (sum of the M − |req| largest free s_i)``, hence

      f(X_S) ≥ f(X)² / S(Z)                                                          (B1)

  (never below the Frank–Wolfe bound ``2f − S``, as ``f²/S − (2f − S) = (f − S)²/S``; equal to
  the optimum at the optimum, where ``S = tr(Z X) = f``).
* D. ``ln det X_S ≤ ln det X + L ln(S/L)``, ``S = tr(X⁻¹X0) + top-sum of tr(X⁻¹A_i)``
  (AM–GM on the eigenvalues of ``X^{-1/2} X_S X^{-1/2}``; :mod:`core.relaxation`'s (1) with the
  prior).                                                                            (B2)

Solvers: ``first_order`` — spectral projected gradient (Barzilai–Borwein steps, non-monotone
Armijo search, projection onto the capped simplex by :func:`core.relaxation.
project_capped_simplex`) on a working set, certified at full-gradient checkpoints; ``conic`` —
cvxpy + Clarabel (``matrix_frac`` for I, ``log_det`` for D) for small N, its point certified by
the same (B1)/(B2). Both run in work coordinates (``CCᵀ = X0 + (M/N)ΣA_i``), where f is the same
and ln det shifts by ``2 ln det C``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.linalg

from core.blas import blas_single_threaded
from core.errors import SelectionError
from core.relaxation import RelaxationError, project_capped_simplex, solve_conic
from core.vocabulary import Outcome, Status

#: Largest N for which ``method="auto"`` solves the conic form.
CONIC_MAX_N = 150
#: Default time cap (s) of the first-order method.
FIRST_ORDER_TIME_S = 8.0
#: Stopping rule, I: ``(f − bound) / f ≤`` this (RMS relative gap about half of it).
I_GAP = 5e-4
#: Stopping rule, D: ``bound − ln det ≤`` this × L.
D_GAP = 4e-5
#: Iterations between full-gradient checkpoints (certificate, new working set).
FULL_EVERY = 15
#: Candidates with the largest s_i added to the working set (beyond z > 0 and 2M).
WORKING_EXTRA = 256
CRITERIA = ("I", "D")


@dataclass(frozen=True, kw_only=True)
class RelaxationBound(Outcome):
    """A certified bound on every selection of ``count`` candidates (with the prior).

    Attributes
    ----------
    criterion : ``"I"`` or ``"D"``.
    bound : I: lower bound on ``tr(W X_S⁻¹)`` (mm², B1); D: upper bound on ``ln det X_S``
        (B2, the caller's units).
    relaxed : the relaxation's objective at ``z`` (I: f(z) ≥ bound; D: ln det X(z) ≤ bound).
    z : array (N,), the final relaxed weights.
    method : ``"conic"`` or ``"first_order"``.
    """

    criterion: str
    bound: float
    relaxed: float
    z: np.ndarray
    method: str

    @property
    def rms_lower_mm(self) -> float:
        """I: ``sqrt(bound)``, a lower bound on the predicted work-pose RMS of any selection."""
        return math.sqrt(max(self.bound, 0.0))


# ============================================================== objective and certificate
class _Relaxed:
    """f, gradient and certificate of the relaxation on work-coordinate blocks."""

    def __init__(
        self,
        U: np.ndarray,
        W: np.ndarray,
        X0: np.ndarray,
        count: int,
        required: np.ndarray,
        criterion: str,
    ) -> None:
        self.N, self.r, self.L = U.shape
        self.flat = U.reshape(-1, self.L)
        self.X0 = X0
        self.count = count
        self.required = required
        self.criterion = criterion
        lam, V = np.linalg.eigh(W)
        keep = lam > max(lam.max(), 0.0) * 1e-14
        self.B = V[:, keep] * np.sqrt(lam[keep])  # W = B Bᵀ (only I uses it)

    def evaluate(
        self, z: np.ndarray, cols: np.ndarray | None = None
    ) -> tuple[float, np.ndarray | None, float]:
        """(φ, s, extra) at z: φ = f (I) or −ln det X (D), to be minimized; s_i (for ``cols``,
        default all) with ∂φ/∂z_i = −s_i; extra = tr(Z X0) (I) or tr(X⁻¹X0) (D).
        (+inf, None, nan) when X(z) is not positive definite."""
        zr = np.repeat(z, self.r)
        nz = zr > 0
        rows = self.flat[nz]
        X = self.X0 + (rows * zr[nz, None]).T @ rows
        try:
            R = np.linalg.cholesky((X + X.T) * 0.5)
        except np.linalg.LinAlgError:
            return math.inf, None, math.nan
        Rinv = scipy.linalg.solve_triangular(R, np.eye(self.L), lower=True, check_finite=False)
        if self.criterion == "I":
            G = Rinv.T @ (Rinv @ self.B)  # K B, (L, k)
            phi = float(np.sum(G * self.B))  # tr(Bᵀ K B) = tr(W K)
            extra = float(np.sum(G * (self.X0 @ G)))  # tr(Bᵀ K X0 K B) = tr(Z X0)
        else:
            G = Rinv.T  # s_i = ‖U_i R⁻ᵀ‖²
            phi = -2.0 * float(np.sum(np.log(np.diag(R))))
            extra = float(np.sum(Rinv * (Rinv @ self.X0)))  # tr(R⁻¹X0R⁻ᵀ)
        if cols is None:
            sub = self.flat
        else:
            sub = self.flat.reshape(self.N, self.r, self.L)[cols].reshape(-1, self.L)
        s = np.sum((sub @ G) ** 2, axis=1).reshape(-1, self.r).sum(axis=1)
        return phi, s, extra

    def certify(self, phi: float, s: np.ndarray | None, extra: float) -> float:
        """A lower bound on φ(X_S) over every selection: (B1) for I, −(B2) for D."""
        S = extra + _top_sum(s, self.count, self.required) if s is not None else math.nan
        if not (S > 0 and math.isfinite(phi)):
            return -math.inf if self.criterion == "D" else 0.0
        if self.criterion == "I":
            return phi * phi / S
        return phi - self.L * math.log(S / self.L)


def _top_sum(values: np.ndarray, count: int, required: np.ndarray) -> float:
    """Σ over the required + the (count − |required|) largest of the others."""
    free = np.ones(values.size, dtype=bool)
    free[required] = False
    rest = values[free]
    k = count - required.size
    top = float(np.sum(np.partition(rest, rest.size - k)[rest.size - k :])) if k > 0 else 0.0
    return float(np.sum(values[required])) + top


# ============================================================== first-order solver
def _first_order(
    rel: _Relaxed,
    z0: np.ndarray | None,
    time_limit_s: float,
    max_iter: int,
    gap_ok: Callable[[float, float], bool],
    decided: Callable[[float, float], bool],
) -> tuple[np.ndarray, float, float, Status, int]:
    """Projected gradient descent on φ; returns (z, φ(z), best certified lower bound, status,
    iterations). ``gap_ok(phi, lower)`` and ``decided(phi, lower)`` end it early."""
    start = time.perf_counter()
    N = rel.N
    required = rel.required
    fixed = np.zeros(N, dtype=bool)
    fixed[required] = True
    free_idx = np.flatnonzero(~fixed)
    m_free = float(rel.count - required.size)
    uniform = np.ones(N)
    uniform[free_idx] = m_free / max(free_idx.size, 1)
    z = uniform.copy()
    if z0 is not None:
        z[free_idx] = project_capped_simplex(np.asarray(z0, dtype=float)[free_idx], m_free)
    phi, s_full, extra = rel.evaluate(z)
    if s_full is None:
        z = uniform.copy()
        phi, s_full, extra = rel.evaluate(z)
        if s_full is None:
            raise SelectionError(
                "the candidates (with the measured poses) do not identify the parameters",
                field="candidates",
            )
    assert s_full is not None  # for the type checker: both branches above set it
    lower = rel.certify(phi, s_full, extra)
    best_z, best_phi = z.copy(), phi
    status: Status = "iteration_limit"
    it = 0
    while it < max_iter:
        if gap_ok(best_phi, lower) or decided(best_phi, lower):
            status = "converged"
            break
        if time.perf_counter() - start >= time_limit_s:
            status = "time_limit"
            break
        sf = s_full[free_idx]
        extra_n = min(free_idx.size, WORKING_EXTRA + 2 * rel.count)
        in_work = z[free_idx] > 0
        if extra_n < free_idx.size:
            in_work[np.argpartition(-sf, extra_n - 1)[:extra_n]] = True
        else:
            in_work[:] = True
        work = free_idx[in_work]
        total = m_free - float(z[free_idx[~in_work]].sum())
        g = -s_full[work]  # ∂φ/∂z on the working set
        alpha = 1.0 / max(float(np.max(np.abs(g))), 1e-300)
        history = [phi]
        for _ in range(FULL_EVERY):
            it += 1
            d = project_capped_simplex(z[work] - alpha * g, total) - z[work]
            slope = float(g @ d)
            if slope >= -1e-15 * max(1.0, abs(phi)):
                break
            ref = max(history[-10:])
            lam = 1.0
            while True:
                z_try = z.copy()
                z_try[work] += lam * d
                phi_try = rel.evaluate(z_try, np.zeros(0, dtype=int))[0]
                if phi_try <= ref + 1e-4 * lam * slope or lam < 1e-10:
                    break
                lam *= 0.5
            if not math.isfinite(phi_try):
                break
            phi_new, s_new, _ = rel.evaluate(z_try, work)
            if s_new is None:
                break
            step, dg = z_try[work] - z[work], -s_new - g
            sy = float(step @ dg)
            alpha = float(step @ step) / sy if sy > 0 else alpha * 4.0
            alpha = min(max(alpha, 1e-14), 1e14)
            z, phi, g = z_try, phi_new, -s_new
            history.append(phi)
            if it >= max_iter or time.perf_counter() - start >= time_limit_s:
                break
        phi, s_new_full, extra = rel.evaluate(z)
        if s_new_full is None:
            break
        s_full = s_new_full
        lower = max(lower, rel.certify(phi, s_full, extra))
        if phi < best_phi:
            best_z, best_phi = z.copy(), phi
    return best_z, best_phi, lower, status, it


# ============================================================== conic solver
def _conic(rel: _Relaxed, U: np.ndarray, time_limit_s: float | None) -> tuple[np.ndarray, int]:
    """The relaxation by cvxpy + Clarabel; returns (z clipped to [0, 1], iterations)."""
    import cvxpy as cp

    N, r, L = U.shape
    A = np.einsum("nri,nrj->nij", U, U).reshape(N, L * L)
    z = cp.Variable(N)
    Xe = rel.X0 + cp.reshape(A.T @ z, (L, L), order="F")
    X = (Xe + Xe.T) / 2
    cons = [cp.sum(z) == rel.count, z >= 0, z <= 1]
    if rel.required.size:
        cons.append(z[rel.required] == 1)
    objective: Any
    if rel.criterion == "I":
        objective = cp.Minimize(cp.matrix_frac(rel.B, X))
    else:
        objective = cp.Maximize(cp.log_det(X))
    problem = cp.Problem(objective, cons)
    solve_conic(problem, time_limit_s)
    if z.value is None:
        raise RelaxationError("relaxation: Clarabel returned no point")
    zc = np.clip(np.asarray(z.value, dtype=float), 0.0, 1.0)
    zc[rel.required] = 1.0
    return zc, int(getattr(problem.solver_stats, "num_iters", 0) or 0)


# ============================================================== the public function
@blas_single_threaded
def relaxation_bound(
    U: np.ndarray,
    count: int,
    *,
    criterion: str = "I",
    W: np.ndarray | None = None,
    prior: np.ndarray | None = None,
    required: np.ndarray | None = None,
    method: str = "auto",
    time_limit_s: float | None = None,
    max_iter: int = 5000,
    z0: np.ndarray | None = None,
    target: float | None = None,
) -> RelaxationBound:
    """Certified bound (B1) / (B2) on every selection of ``count`` candidates.

    Parameters
    ----------
    U : array (N, r, L), whitened candidate blocks.
    count : M.
    criterion : ``"I"`` (needs ``W``) or ``"D"``.
    W : array (L, L), the work matrix (I).
    prior : X0 (L, L), information already measured (default 0).
    required : indices fixed at z = 1.
    method : ``"auto"`` (conic when N ≤ :data:`CONIC_MAX_N`, else first-order), ``"conic"``
        or ``"first_order"``. A failed conic solve falls back to the first-order method (with a
        warning).
    time_limit_s : cap on the solve (default :data:`FIRST_ORDER_TIME_S` for the first-order).
    max_iter : first-order iteration cap.
    z0 : first-order start (e.g. the weights of a nearby count).
    target : I only: stop as soon as the bound exceeds ``target`` (mm², no selection reaches
        it) or the relaxed value falls to it (the bound cannot exceed it) — for bisection.
    """
    start = time.perf_counter()
    if criterion not in CRITERIA:
        raise SelectionError(f"expected one of {list(CRITERIA)}, got {criterion!r}", "criterion")
    if method not in ("auto", "conic", "first_order"):
        raise SelectionError(
            f"expected 'auto', 'conic' or 'first_order', got {method!r}", field="method"
        )
    U = np.asarray(U, dtype=float)
    N, r, L = U.shape
    req = np.zeros(0, dtype=int) if required is None else np.asarray(required, dtype=int)
    if not (max(1, req.size) <= count <= N):
        raise SelectionError(f"expected from {max(1, req.size)} to {N}, got {count}", "count")
    if criterion == "I" and W is None:
        raise SelectionError("criterion I needs the work matrix W", field="work")
    X0 = np.zeros((L, L)) if prior is None else np.asarray(prior, dtype=float)
    flat = U.reshape(-1, L)
    total = X0 + (flat.T @ flat) * (count / N)
    try:
        C = np.linalg.cholesky((total + total.T) * 0.5)
    except np.linalg.LinAlgError:
        raise SelectionError(
            "the candidates (with the measured poses) do not identify the parameters",
            field="candidates",
        ) from None
    Cinv = scipy.linalg.solve_triangular(C, np.eye(L), lower=True)
    Uw = U @ Cinv.T
    X0w = Cinv @ X0 @ Cinv.T
    Ww = Cinv @ (np.zeros((L, L)) if W is None else np.asarray(W, float)) @ Cinv.T
    shift = 2.0 * float(np.sum(np.log(np.diag(C))))  # ln det X = ln det X_work + shift
    rel = _Relaxed(Uw, (Ww + Ww.T) * 0.5, (X0w + X0w.T) * 0.5, count, req, criterion)
    warnings: list[str] = []
    if method == "auto":
        method = "conic" if N <= CONIC_MAX_N else "first_order"
    z = None
    iterations = 0
    status: Status = "converged"
    if method == "conic":
        try:
            z, iterations = _conic(rel, Uw, time_limit_s)
        except RelaxationError as exc:
            warnings.append(f"{exc}; the first-order method was used instead")
            method = "first_order"
    if criterion == "I":

        def gap_ok(phi: float, lower: float) -> bool:
            return phi - lower <= I_GAP * phi

        def decided(phi: float, lower: float) -> bool:
            return target is not None and (lower > target or phi <= target)
    else:

        def gap_ok(phi: float, lower: float) -> bool:
            return phi - lower <= D_GAP * L

        def decided(phi: float, lower: float) -> bool:
            return False

    if z is not None:  # certify the conic point; polish with a few first-order steps if loose
        phi, s, extra = rel.evaluate(z)
        lower = rel.certify(phi, s, extra) if s is not None else rel.certify(math.inf, s, 0.0)
        if s is None or not gap_ok(phi, lower):
            z, phi, lower2, status, iterations2 = _first_order(
                rel, z, 1.0 if time_limit_s is None else time_limit_s, 500, gap_ok, decided
            )
            lower = max(lower, lower2)
            iterations += iterations2
            warnings.append("relaxation: the conic point was polished by first-order steps")
    else:
        limit = FIRST_ORDER_TIME_S if time_limit_s is None else time_limit_s
        z, phi, lower, status, iterations = _first_order(rel, z0, limit, max_iter, gap_ok, decided)
    if criterion == "I":
        bound, relaxed = lower, phi
    else:
        bound, relaxed = -lower + shift, -phi + shift
    if status == "time_limit":
        warnings.append("relaxation: stopped at the time limit; its bound is valid but looser")
    messages = {
        "converged": "the certified bound is within the gap tolerance of the relaxation",
        "time_limit": "stopped at the time limit; the bound is certified but looser",
        "iteration_limit": "stopped at the iteration cap; the bound is certified but looser",
    }
    return RelaxationBound(
        criterion=criterion,
        bound=float(bound),
        relaxed=float(relaxed),
        z=z,
        method=method,
        status=status,
        message=messages[status],
        iterations=iterations,
        elapsed_s=time.perf_counter() - start,
        warnings=tuple(warnings),
    )
