"""The state of the task-space kernels: problem in work coordinates and rank-r updates.

For candidate blocks U_i (r × L, whitened rows of E; ``A_i = U_iᵀU_i``), prior information X0
and the work matrix W (:mod:`core.task_space`), the criteria on ``X_S = X0 + Σ_{i∈S} A_i``
(regularized by δI while singular) are, to be minimized,

    I:  f(S) = tr(W X_S⁻¹)                                                           (I2)
    D:  f(S) = −ln det X_S   (the next best poses for D on top of a prior)

:class:`IState` keeps, with K = X⁻¹, every candidate's ``P_i = U_i K U_iᵀ`` and
``H_i = U_i K W K U_iᵀ`` (r × r, component-major (r, r, N), as the D kernels of
:mod:`core.selection` keep theirs), so that the add gain is ``tr((I + P_i)⁻¹ H_i)`` (I) or
``ln det(I + P_i)`` (D) for all candidates at once. After ``X += VᵀDV`` (a pick or a swap) with
``G = D + V K Vᵀ = QΛQᵀ``, ``c = K VᵀQ``, ``K' = K − cΛ⁻¹cᵀ``: ``P_i −= C_iΛ⁻¹C_iᵀ`` and
``H_i −= C_iΛ⁻¹E_iᵀ + E_iΛ⁻¹C_iᵀ − C_iΛ⁻¹(cᵀWc)Λ⁻¹C_iᵀ`` with ``C_i = U_i c``,
``E_i = U_i K W c``: two (2k × L)(L × rN) products per update, no L × L work per candidate.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from core.errors import SelectionError

#: Regularization δ of X in work coordinates (an average M-pose design has X ≈ I there).
REGULARIZATION = 1e-7
#: Updates between recomputations of P and H from scratch (against drift).
REFRESH = 16
#: Relative drop of f after which P and H are recomputed (leaving the regularized regime).
REFRESH_DROP = 1e-3
#: Relative improvement a swap must exceed (I).
SWAP_TOL = 1e-10
#: Column block of the wide products (cache-sized, as in core.selection).
_WIDE_BLOCK = 4096


@dataclass(frozen=True)
class WorkProblem:
    """Blocks, W and X0 in work coordinates ``U_i C⁻ᵀ``, ``C⁻¹WC⁻ᵀ``, ``C⁻¹X0C⁻ᵀ`` with
    ``CCᵀ = X0 + (M/N) Σ A_i`` (f is invariant, X ≈ I for an average design)."""

    U: np.ndarray  # (N, r, L)
    Ut: np.ndarray  # (L, r, N) contiguous
    B: np.ndarray  # (L, k): W = B Bᵀ
    W: np.ndarray
    X0: np.ndarray
    base: np.ndarray  # X0 + δI
    criterion: str = "I"  # "I": f = tr(W X⁻¹); "D": f = −ln det X (W unused)

    @classmethod
    def of(
        cls,
        U: np.ndarray,
        W: np.ndarray | None,
        X0: np.ndarray | None,
        count: int,
        criterion: str = "I",
    ) -> WorkProblem:
        N, r, L = U.shape
        flat = U.reshape(-1, L)
        X0 = np.zeros((L, L)) if X0 is None else (np.asarray(X0, float) + np.asarray(X0).T) / 2
        total = X0 + (flat.T @ flat) * (max(count, 1) / N)
        try:
            C = np.linalg.cholesky((total + total.T) * 0.5)
        except np.linalg.LinAlgError:
            raise SelectionError(
                "the candidates (with the measured poses) do not identify the parameters",
                field="candidates",
            ) from None
        Cinv = scipy.linalg.solve_triangular(C, np.eye(L), lower=True)
        Uw = U @ Cinv.T
        Ww = Cinv @ (np.zeros((L, L)) if W is None else W) @ Cinv.T
        X0w = Cinv @ X0 @ Cinv.T
        return cls.on(Uw, (Ww + Ww.T) * 0.5, (X0w + X0w.T) * 0.5, criterion)

    @classmethod
    def on(cls, U: np.ndarray, W: np.ndarray, X0: np.ndarray, criterion: str = "I") -> WorkProblem:
        """The problem on blocks already in work coordinates (a pool of candidates)."""
        L = U.shape[2]
        lam, V = np.linalg.eigh(W)
        keep = lam > lam.max() * 1e-14 if lam.max() > 0 else lam > 0
        B = V[:, keep] * np.sqrt(lam[keep])
        return cls(
            U=U,
            Ut=np.ascontiguousarray(U.transpose(2, 1, 0)),
            B=np.ascontiguousarray(B),
            W=W,
            X0=X0,
            base=X0 + REGULARIZATION * np.eye(L),
            criterion=criterion,
        )

    def subset(self, idx: np.ndarray) -> WorkProblem:
        return WorkProblem.on(self.U[idx], self.W, self.X0, self.criterion)

    def gram(self, idx: np.ndarray) -> np.ndarray:
        rows = self.U[np.asarray(idx, dtype=int)].reshape(-1, self.U.shape[2])
        return rows.T @ rows

    def value(self, idx: np.ndarray, regularized: bool = True) -> float:
        """f of a selection, with or without δI: ``tr(W X_S⁻¹)`` (I2) or ``−ln det X_S`` (D,
        work coordinates); +inf when X_S is not positive definite."""
        X = (self.base if regularized else self.X0) + self.gram(idx)
        if self.criterion == "D":
            sign, logdet = np.linalg.slogdet((X + X.T) * 0.5)
            return -float(logdet) if sign > 0 else math.inf
        return trace_w_inv(self.W, X)

    def tolerance(self, value: float) -> float:
        """Smallest improvement of f that counts (relative for I, absolute-ish for D)."""
        if self.criterion == "D":
            return 1e-9 * max(1.0, abs(value))
        return SWAP_TOL * max(abs(value), 1e-300)


def trace_w_inv(W: np.ndarray, X: np.ndarray) -> float:
    """``tr(W X⁻¹)`` by Cholesky; +inf when X is not positive definite."""
    try:
        c = np.linalg.cholesky((X + X.T) * 0.5)
    except np.linalg.LinAlgError:
        return math.inf
    Linv = scipy.linalg.solve_triangular(c, np.eye(X.shape[0]), lower=True)
    return float(np.sum((Linv @ W) * Linv))


def _matmul_wide(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """``A @ B`` for a short A (p × L) and a very wide B (L × n), in cache-sized column blocks."""
    out = np.empty((A.shape[0], B.shape[1]))
    for lo in range(0, B.shape[1], _WIDE_BLOCK):
        np.matmul(A, B[:, lo : lo + _WIDE_BLOCK], out=out[:, lo : lo + _WIDE_BLOCK])
    return out


def _inv_spd(X: np.ndarray) -> np.ndarray:
    c = scipy.linalg.cho_factor((X + X.T) * 0.5, lower=True, check_finite=False)
    inv = scipy.linalg.cho_solve(c, np.eye(X.shape[0]), check_finite=False)
    return (inv + inv.T) * 0.5


def _trace_solve_cm(P: np.ndarray, H: np.ndarray) -> np.ndarray:
    """``tr((I + P_n)⁻¹ H_n)`` for symmetric P, H stored component-major (r, r, N) → (N,).

    Closed forms (adjugate) for r ≤ 3, a stacked solve otherwise.
    """
    r = P.shape[0]
    if r == 1:
        return H[0, 0] / (1.0 + P[0, 0])
    if r == 2:
        a, b, d = 1.0 + P[0, 0], P[0, 1], 1.0 + P[1, 1]
        det = a * d - b * b
        return (d * H[0, 0] + a * H[1, 1] - 2.0 * b * H[0, 1]) / det
    if r == 3:
        a, b, c = 1.0 + P[0, 0], 1.0 + P[1, 1], 1.0 + P[2, 2]
        d, e, f = P[0, 1], P[1, 2], P[0, 2]
        # adjugate of [[a, d, f], [d, b, e], [f, e, c]]
        A00, A11, A22 = b * c - e * e, a * c - f * f, a * b - d * d
        A01, A12, A02 = f * e - d * c, d * f - a * e, d * e - b * f
        det = a * A00 + d * A01 + f * A02
        num = (
            A00 * H[0, 0]
            + A11 * H[1, 1]
            + A22 * H[2, 2]
            + 2.0 * (A01 * H[0, 1] + A12 * H[1, 2] + A02 * H[0, 2])
        )
        return num / det
    S = np.eye(r)[None] + P.transpose(2, 0, 1)
    return np.trace(np.linalg.solve(S, H.transpose(2, 0, 1)), axis1=1, axis2=2)


def _logdet_eye_plus_cm(P: np.ndarray) -> np.ndarray:
    """``ln det(I + P_n)`` for symmetric P component-major (r, r, N) → (N,); −inf where the
    determinant is not positive."""
    r = P.shape[0]
    if r == 1:
        det = 1.0 + P[0, 0]
    elif r == 2:
        det = (1.0 + P[0, 0]) * (1.0 + P[1, 1]) - P[0, 1] * P[0, 1]
    elif r == 3:
        a, b, c = 1.0 + P[0, 0], 1.0 + P[1, 1], 1.0 + P[2, 2]
        d, e, f = P[0, 1], P[1, 2], P[0, 2]
        det = a * (b * c - e * e) - d * (d * c - e * f) + f * (d * e - b * f)
    else:
        sign, ld = np.linalg.slogdet(np.eye(r)[None] + P.transpose(2, 0, 1))
        return np.where(sign > 0, ld, -np.inf)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(det > 0, np.log(np.where(det > 0, det, 1.0)), -np.inf)


# ============================================================== the incremental state
class IState:
    """X = X0 + δI + Σ_S A_i, K = X⁻¹, f = tr(WK), and every candidate's P_i, H_i (r, r, N)."""

    def __init__(self, prob: WorkProblem, selected: np.ndarray) -> None:
        self.prob = prob
        self.Ut_flat = prob.Ut.reshape(prob.Ut.shape[0], -1)
        L, r, N = prob.Ut.shape
        self.X = prob.base + prob.gram(selected)
        self.P = np.empty((r, r, N))
        self.H = np.empty((r, r, N))
        self.refresh()

    def refresh(self) -> None:
        """K, f, P and H from scratch."""
        prob = self.prob
        L, r, N = prob.Ut.shape
        self.K = _inv_spd(self.X)
        self.f = self._f()
        c = np.linalg.cholesky(self.K)  # K = c cᵀ: P_i = ‖cᵀU_iᵀ‖², H_i = ‖BᵀK U_iᵀ‖²
        F = np.vstack([c.T, prob.B.T @ self.K])
        G = _matmul_wide(F, self.Ut_flat).reshape(-1, r, N)
        _syrk_cm(G[:L], self.P)
        _syrk_cm(G[L:], self.H)
        self.f_refresh = self.f
        self.updates = 0

    def _f(self) -> float:
        if self.prob.criterion == "D":
            return -2.0 * float(np.sum(np.log(np.diag(np.linalg.cholesky(self.X)))))
        return float(np.sum(self.prob.W * self.K))

    def add_gains(self) -> np.ndarray:
        """``f(X) − f(X + A_i)`` for every candidate (N,): (I2) by the add formula, D by the
        determinant lemma ``ln det(I + P_i)``."""
        if self.prob.criterion == "D":
            return _logdet_eye_plus_cm(self.P)
        return _trace_solve_cm(self.P, self.H)

    def update(self, add: int | None, remove: int | None) -> None:
        """X += A_add − A_remove, with P, H and K by one rank-k Woodbury step."""
        prob = self.prob
        U = prob.U
        L, r, N = prob.Ut.shape
        blocks, signs = [], []
        for idx, sign in ((add, 1.0), (remove, -1.0)):
            if idx is not None:
                blocks.append(U[idx])
                signs.append(np.full(r, sign))
        V = np.concatenate(blocks)
        D = np.concatenate(signs)
        KVt = self.K @ V.T
        G = np.diag(D) + V @ KVt
        lam, Q = np.linalg.eigh((G + G.T) * 0.5)
        c = KVt @ Q  # (L, k)
        KWc = self.K @ (prob.W @ c)
        S = c.T @ prob.W @ c  # (k, k)
        k = lam.size
        CE = _matmul_wide(np.vstack([c.T, KWc.T]), self.Ut_flat).reshape(2 * k, r, N)
        Cc, Ee = CE[:k], CE[k:]
        Cw = Cc / lam[:, None, None]
        E2 = Ee - 0.5 * np.einsum("kl,lbn->kbn", S, Cw)
        for a in range(r):  # upper triangle, mirrored
            dp = np.einsum("kn,kbn->bn", Cw[:, a], Cc[:, a:])
            dh = np.einsum("kn,kbn->bn", Cw[:, a], E2[:, a:]) + np.einsum(
                "kn,kbn->bn", E2[:, a], Cw[:, a:]
            )
            self.P[a, a:] -= dp
            self.P[a + 1 :, a] -= dp[1:]
            self.H[a, a:] -= dh
            self.H[a + 1 :, a] -= dh[1:]
        self.X = self.X + V.T @ (D[:, None] * V)
        self.X = (self.X + self.X.T) * 0.5
        self.updates += 1
        self.K = _inv_spd(self.X)
        self.f = self._f()
        drop = prob.criterion == "I" and self.f < REFRESH_DROP * self.f_refresh
        if self.updates >= REFRESH or drop:
            self.refresh()


def _syrk_cm(G: np.ndarray, out: np.ndarray) -> None:
    """``out[a, b] = Σ_k G[k, a] G[k, b]`` for G (k, r, N), out (r, r, N), symmetric."""
    r = G.shape[1]
    for a in range(r):
        v = np.einsum("kn,kbn->bn", G[:, a], G[:, a:])
        out[a, a:] = v
        out[a + 1 :, a] = v[1:]


class _Clock:
    def __init__(self, time_limit_s: float | None) -> None:
        self.start = time.perf_counter()
        self.deadline = math.inf if time_limit_s is None else self.start + time_limit_s
        self.hit = False

    def over(self) -> bool:
        if time.perf_counter() >= self.deadline:
            self.hit = True
        return self.hit

    def elapsed(self) -> float:
        return time.perf_counter() - self.start
