"""Small dense linear algebra of the selection kernels (SPD inverses, log-determinants, Gram sums).

D is evaluated with Cholesky/slogdet (−inf when not positive definite), never ``log(det(·))``
of a large matrix; the closed forms are for the r × r (r ≤ 3) blocks of one candidate.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.linalg


def inv_spd(X: np.ndarray) -> np.ndarray:
    """Inverse of a symmetric positive definite matrix (Cholesky), symmetrized."""
    c = scipy.linalg.cho_factor(X, lower=True, check_finite=False)
    inv = scipy.linalg.cho_solve(c, np.eye(X.shape[0]), check_finite=False)
    return (inv + inv.T) * 0.5


def logdet_spd(X: np.ndarray) -> float:
    """``ln det X`` by slogdet; −inf when X is not positive definite."""
    sign, value = np.linalg.slogdet(X)
    return float(value) if sign > 0 else -math.inf


def logdet_batch(S: np.ndarray) -> np.ndarray:
    """``ln det`` of a stack of small matrices with positive determinant (shape (..., r, r)).

    Closed forms for r ≤ 3, slogdet otherwise; a non-positive determinant gives −inf.
    """
    r = S.shape[-1]
    if r == 1:
        det = S[..., 0, 0]
    elif r == 2:
        det = S[..., 0, 0] * S[..., 1, 1] - S[..., 0, 1] * S[..., 1, 0]
    elif r == 3:
        a = S
        det = (
            a[..., 0, 0] * (a[..., 1, 1] * a[..., 2, 2] - a[..., 1, 2] * a[..., 2, 1])
            - a[..., 0, 1] * (a[..., 1, 0] * a[..., 2, 2] - a[..., 1, 2] * a[..., 2, 0])
            + a[..., 0, 2] * (a[..., 1, 0] * a[..., 2, 1] - a[..., 1, 1] * a[..., 2, 0])
        )
    else:
        sign, value = np.linalg.slogdet(S)
        return np.where(sign > 0, value, -np.inf)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(det > 0, np.log(np.where(det > 0, det, 1.0)), -np.inf)


def gram(U: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """``Σ_{i∈idx} U_iᵀU_i`` for blocks U (N, r, L)."""
    rows = U[np.asarray(idx, dtype=int)].reshape(-1, U.shape[2])
    return rows.T @ rows


def quad_diag(W: np.ndarray, U: np.ndarray) -> np.ndarray:
    """``W_i U_iᵀ`` per candidate: (N, r, L) × (N, r, L) → (N, r, r)."""
    return np.matmul(W, U.transpose(0, 2, 1))
