"""Coordinate changes that keep the relaxation's solvers well scaled, and their logdet shifts.

Both are congruences ``A_i → T A_i Tᵀ`` (blocks ``U_i → U_i Tᵀ``), under which
``ln det X_S`` shifts by the same constant ``2 ln |det T|`` for every selection: selections,
the relaxation's optimum and bound (1) are unchanged up to that shift.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg

from core.relaxation.result import RelaxationError


def equilibrate(U: np.ndarray) -> tuple[np.ndarray, float]:
    """Column equilibration: ``U D`` with ``D = diag(ΣU_iᵀU_i)^(-1/2)`` so the scaled Gram
    matrix has a unit diagonal, and ``shift = −2 Σ ln D_kk`` (ln det X = scaled + shift).

    Columns in mm and rad mix scales of 1e±6; Clarabel's interior point method stops at reduced
    accuracy on such cones, and a Cholesky of the unscaled Gram matrix loses digits.
    """
    L = U.shape[2]
    sq = np.einsum("nrl,nrl->l", U, U)
    if np.any(sq <= 0):
        bad = int(np.flatnonzero(sq <= 0)[0])
        raise RelaxationError(
            f"relaxation: column {bad} of the blocks is zero (Σ A_i singular); hint: leave out "
            "parameters the candidates do not identify"
        )
    d = 1.0 / np.sqrt(sq)
    return U * d.reshape(1, 1, L), float(-2.0 * np.sum(np.log(d)))


def whiten_with_factor(U: np.ndarray, count: int) -> tuple[np.ndarray, float, np.ndarray]:
    """``U_i C⁻ᵀ`` with ``CCᵀ = (M/N) Σ A_i`` (lower Cholesky), ``2 ln det C``, and C."""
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
    """``U_i C⁻ᵀ`` with ``CCᵀ = (M/N) Σ A_i``, and ``2 ln det C`` (ln det X = work + shift).

    Equilibrated first (:func:`equilibrate`) so the Cholesky factor is accurate however the
    columns are scaled.
    """
    Ue, shift_e = equilibrate(U)
    Uw, shift_w, _ = whiten_with_factor(Ue, count)
    return Uw, shift_e + shift_w
