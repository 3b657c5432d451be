"""Certified bounds of pose selection from any weight matrix (Joshi & Boyd 2009, Fenchel).

For any X ≻ 0 (e.g. X(z) at a solver's final z), Fenchel's inequality
``ln det Y ≤ −ln det W − L + tr(WY)`` with ``W = t X⁻¹`` and ``tr(W X_S) ≤ t·S``,
``S = Σ_req g_i + (sum of the M − |req| largest free g_i)``, ``g_i = tr(X⁻¹A_i)``, optimized
over t > 0, gives

    ln det X_S ≤ B(X) = ln det X + L ln(S / L)                                 (1)

for every feasible selection S. Since ``Σ z_i g_i = L`` and ``ln x ≤ x − 1``, (1) is never above
the Frank–Wolfe gap bound ``ln det X + S − Σ z_i g_i``, and both equal the optimum at the
optimum. Analogous bounds for the other criteria (any W ⪰ 0):

* E: ``λ_min(X_S) ≤ tr(Z X_S) ≤ S(Z)`` for Z ⪰ 0, tr Z = 1 (Z from the conic dual, or vvᵀ);
* A: ``tr(X_S⁻¹) ≥ tr(W^{1/2})² / S(W)`` from ``tr(Y⁻¹) + s·tr(WY) ≥ 2√s tr(W^{1/2})``; with
  ``W = X⁻²`` this is ``tr(X⁻¹)² / S(X⁻²)``.

Certificates never trust a solver's objective value: they are recomputed from its point.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.linalg


def top_sum(values: np.ndarray, count: int, required: np.ndarray) -> float:
    """Σ over required + the (count − |required|) largest of the others (S of bound (1))."""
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
    S = top_sum(block_traces(U, Xinv), count, np.asarray(required, dtype=int))
    return logdet + L * math.log(S / L) if S > 0 else math.inf


def e_bound(U: np.ndarray, Z: np.ndarray, count: int, required: np.ndarray) -> float:
    """Upper bound on λ_min(X_S) from any PSD Z: ``S(Z / tr Z)`` (projected onto PSD first)."""
    w, v = np.linalg.eigh((Z + Z.T) * 0.5)
    w = np.clip(w, 0.0, None)
    if w.sum() <= 0:
        return math.inf
    Zp = (v * (w / w.sum())) @ v.T
    return top_sum(block_traces(U, Zp), count, np.asarray(required, dtype=int))


def a_bound(U: np.ndarray, X: np.ndarray, count: int, required: np.ndarray) -> float:
    """Lower bound on tr(X_S⁻¹) from any X ≻ 0: ``tr(X⁻¹)² / S(X⁻²)``; 0 if X is singular."""
    try:
        c = scipy.linalg.cho_factor(X, lower=True, check_finite=False)
    except np.linalg.LinAlgError:
        return 0.0
    Xinv = scipy.linalg.cho_solve(c, np.eye(X.shape[0]), check_finite=False)
    S = top_sum(block_traces(U, Xinv @ Xinv), count, np.asarray(required, dtype=int))
    return float(np.trace(Xinv)) ** 2 / S if S > 0 else 0.0
