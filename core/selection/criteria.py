"""Selection criteria on work-coordinate blocks U (N, r, L): value, add gains, swap gains.

Larger is better for every criterion: ``D``: ``ln det X``; ``E``: ``λ_min(X)``;
``A``: ``−tr(X⁻¹)``, with X = δI + Σ_S A_i (δ = :data:`REGULARIZATION`). Add gains use the
matrix determinant lemma (D), Woodbury (A) or λ_min on a shortlist (E); swap gains the 2r
Woodbury identity (A) or λ_min directly (E). The D exchange itself is
:mod:`core.selection.d_kernels`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from core.selection.linalg import gram, inv_spd, logdet_batch, logdet_spd, quad_diag

#: Regularization δ of X (work coordinates, where an average M-design has X ≈ I): while X_S is
#: singular it makes the first picks the ones that raise the rank.
REGULARIZATION = 1e-7
#: Relative tolerance below which a D gain is no improvement (rounding of ln det).
D_TOLERANCE = 1e-9
#: Relative tolerance of the E and A gains (their values span many decades).
EA_TOLERANCE = 1e-10
#: Smallest absolute scale of the E/A tolerance.
EA_TOLERANCE_FLOOR = 1e-300


class _Criterion:
    """A criterion on work-coordinate blocks U (N, r, L): value, add gains, swap gains."""

    name = "D"

    def __init__(self, U: np.ndarray, delta: float) -> None:
        self.U = U
        self.delta = delta
        self.L = U.shape[2]
        self.r = U.shape[1]
        self.eye_r = np.eye(self.r)
        self._ut: np.ndarray | None = None

    def component_major(self) -> np.ndarray:
        """U as (L, r, N), contiguous (built once): the D kernels' layout for products over
        all candidates."""
        if self._ut is None:
            self._ut = np.ascontiguousarray(self.U.transpose(2, 1, 0))
        return self._ut

    def base(self, selected: np.ndarray) -> np.ndarray:
        """Regularized information matrix ``δI + Σ_S A_i``."""
        return self.delta * np.eye(self.L) + gram(self.U, selected)

    def value(self, X: np.ndarray) -> float:
        raise NotImplementedError

    def add_gains(self, X: np.ndarray, idx: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def first_order(self, X: np.ndarray) -> tuple[np.ndarray, Any]:
        """Per-candidate t_i with ``gain(i in, j out) ≤ t_i − t_j``, and a cache for pairs."""
        raise NotImplementedError

    def pair_gains(
        self, X: np.ndarray, cache: Any, cand: np.ndarray, out: np.ndarray
    ) -> np.ndarray:
        raise NotImplementedError

    def tolerance(self, value: float) -> float:
        return D_TOLERANCE * max(1.0, abs(value))


class _DCriterion(_Criterion):
    name = "D"

    def value(self, X: np.ndarray) -> float:
        return logdet_spd(X)

    def add_gains(self, X: np.ndarray, idx: np.ndarray) -> np.ndarray:
        Ui = self.U[idx]
        P = quad_diag(Ui @ inv_spd(X), Ui)
        return logdet_batch(self.eye_r + P)

    def first_order(self, X: np.ndarray) -> tuple[np.ndarray, Any]:
        """Leverages ``t_i = tr(X⁻¹A_i)`` (the D exchange itself is :func:`_exchange_d`)."""
        Xinv = inv_spd(X)
        W = self.U @ Xinv
        P = quad_diag(W, self.U)
        return np.trace(P, axis1=1, axis2=2), (W, P)


class _ACriterion(_Criterion):
    name = "A"

    def value(self, X: np.ndarray) -> float:
        return -float(np.trace(inv_spd(X)))

    def add_gains(self, X: np.ndarray, idx: np.ndarray) -> np.ndarray:
        Ui = self.U[idx]
        W = Ui @ inv_spd(X)
        P = quad_diag(W, Ui)
        H = np.matmul(W, W.transpose(0, 2, 1))
        return np.einsum("nab,nba->n", np.linalg.inv(self.eye_r + P), H)

    def first_order(self, X: np.ndarray) -> tuple[np.ndarray, Any]:
        Xinv = inv_spd(X)
        W = self.U @ Xinv
        H = np.matmul(W, W.transpose(0, 2, 1))
        P = quad_diag(W, self.U)
        return np.trace(H, axis1=1, axis2=2), (W, P, H)

    def pair_gains(
        self, X: np.ndarray, cache: Any, cand: np.ndarray, out: np.ndarray
    ) -> np.ndarray:
        # tr(X'⁻¹) = tr X⁻¹ − tr(G⁻¹ H), X' = X + VᵀDV, V = [U_i; U_j], D = diag(I, −I),
        # G = D + V X⁻¹ Vᵀ, H = V X⁻² Vᵀ (Woodbury).
        W, P, H = cache
        r, c, m = self.r, len(cand), len(out)
        Wi = W[cand].reshape(-1, self.L)
        Wo = W[out].reshape(-1, self.L)
        Pij = (Wi @ self.U[out].reshape(-1, self.L).T).reshape(c, r, m, r).transpose(0, 2, 1, 3)
        Hij = (Wi @ Wo.T).reshape(c, r, m, r).transpose(0, 2, 1, 3)
        G = np.empty((c, m, 2 * r, 2 * r))
        G[:, :, :r, :r] = (self.eye_r + P[cand])[:, None]
        G[:, :, :r, r:] = Pij
        G[:, :, r:, :r] = Pij.transpose(0, 1, 3, 2)
        G[:, :, r:, r:] = (P[out] - self.eye_r)[None]
        Hm = np.empty_like(G)
        Hm[:, :, :r, :r] = H[cand][:, None]
        Hm[:, :, :r, r:] = Hij
        Hm[:, :, r:, :r] = Hij.transpose(0, 1, 3, 2)
        Hm[:, :, r:, r:] = H[out][None]
        try:
            sol = np.linalg.solve(G, Hm)
        except np.linalg.LinAlgError:
            return np.full((c, m), -np.inf)
        return np.trace(sol, axis1=2, axis2=3)

    def tolerance(self, value: float) -> float:
        return EA_TOLERANCE * max(EA_TOLERANCE_FLOOR, abs(value))


class _ECriterion(_Criterion):
    name = "E"
    #: candidates evaluated exactly per step (ranked by the first-order bound).
    shortlist = 256
    #: candidates (in) evaluated exactly per exchange step, against every free pose (out).
    exchange_shortlist = 64

    def value(self, X: np.ndarray) -> float:
        return float(np.linalg.eigvalsh(X)[0])

    def add_gains(self, X: np.ndarray, idx: np.ndarray) -> np.ndarray:
        lam0 = self.value(X)
        Ui = self.U[idx]
        Y = X[None] + np.matmul(Ui.transpose(0, 2, 1), Ui)
        return np.linalg.eigvalsh(Y)[:, 0] - lam0

    def first_order(self, X: np.ndarray) -> tuple[np.ndarray, Any]:
        _, vecs = np.linalg.eigh(X)
        v = vecs[:, 0]
        return np.sum((self.U @ v) ** 2, axis=1), None

    def pair_gains(
        self, X: np.ndarray, cache: Any, cand: np.ndarray, out: np.ndarray
    ) -> np.ndarray:
        lam0 = self.value(X)
        Ai = np.matmul(self.U[cand].transpose(0, 2, 1), self.U[cand])
        Aj = np.matmul(self.U[out].transpose(0, 2, 1), self.U[out])
        Y = X[None, None] + Ai[:, None] - Aj[None]
        return np.linalg.eigvalsh(Y)[..., 0] - lam0

    def tolerance(self, value: float) -> float:
        return EA_TOLERANCE * max(EA_TOLERANCE_FLOOR, abs(value))


CRITERION_CLASSES: dict[str, type[_Criterion]] = {
    "D": _DCriterion,
    "E": _ECriterion,
    "A": _ACriterion,
}
