"""Task-space (I-optimal) pose selection: minimize the predicted TCP variance where the robot works.

For candidate blocks U_i (r × L, whitened rows of E; ``A_i = U_iᵀU_i``), prior information X0
of poses already measured (L × L, PSD, may be 0) and the work matrix W (:mod:`core.task_space`),
a selection S is scored by

    f(S) = tr(W X_S⁻¹),   X_S = X0 + Σ_{i∈S} A_i                                      (I2)

(the mean predicted squared TCP error over the work poses, mm²). While X_S is singular, X is
regularized by δI (δ = :data:`REGULARIZATION` in work coordinates, as the D greedy does): the
first picks are then the ones that raise the rank where W needs it.

Updates (Woodbury), with K = X⁻¹, ``P_i = U_i K U_iᵀ``, ``H_i = U_i K W K U_iᵀ`` (r × r):

* add i:  ``f(X + A_i) = f(X) − tr((I + P_i)⁻¹ H_i)``;
* remove j: ``f(X − A_j) = f(X) + tr(Q_j⁻¹ H_j)``, ``Q_j = I − P_j = Z_j⁻ᵀZ_j⁻¹``;
* swap (i in, j out): after removing j, ``P_i ← P_i + YYᵀ``,
  ``H_i ← H_i + Y Ŷᵀ + Ŷ Yᵀ + Y T_j Yᵀ`` with ``Y = U_i K U_jᵀ Z_j``, ``Ŷ = U_i K W K U_jᵀ Z_j``,
  ``T_j = Z_jᵀ H_j Z_j`` (all pairs from two products), then the add formula.

Every P_i and H_i (component-major, (r, r, N), as the D kernels of :mod:`core.selection` keep
theirs) is updated after a pick or a swap by one rank-k step: with ``X += VᵀDV`` and
``G = D + V K Vᵀ = QΛQᵀ``, ``c = K VᵀQ``, ``K' = K − cΛ⁻¹cᵀ``;
``P_i −= C_iΛ⁻¹C_iᵀ`` and ``H_i −= C_iΛ⁻¹E_iᵀ + E_iΛ⁻¹C_iᵀ − C_iΛ⁻¹(cᵀWc)Λ⁻¹C_iᵀ`` with
``C_i = U_i c``, ``E_i = U_i K W c``: two (2k × L)(L × rN) products per update, no L × L work per
candidate.

Methods: ``greedy`` (best exact add gain, every step), ``exchange`` (greedy, then the best
improving swap of a shortlist of the best adders, or — when none improves — of every candidate,
until no swap improves: a 1-exchange local optimum), ``auto`` (exchange, a start rounded from the
relaxation's weights when given, and seeded perturbation restarts on a pool, polished over all
candidates).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from core.blas import blas_single_threaded
from core.errors import SelectionError
from core.vocabulary import Outcome, Status

#: Regularization δ of X in work coordinates (an average M-pose design has X ≈ I there).
REGULARIZATION = 1e-7
#: Default perturbation restarts of ``auto``.
DEFAULT_RESTARTS = 8
#: Best adders evaluated against every free selected pose first in each exchange iteration.
SHORTLIST = 64
#: Candidates beyond the selection and the relaxation's support in the restarts' pool (+ 4M).
POOL_EXTRA = 200
#: Cap on accepted swaps per exchange run.
MAX_SWAPS = 10_000
#: Pair-matrix elements evaluated per chunk of the full exchange pass.
CHUNK_ELEMENTS = 2_000_000
#: Updates between recomputations of P and H from scratch (against drift).
REFRESH = 16
#: Relative drop of f after which P and H are recomputed (leaving the regularized regime).
REFRESH_DROP = 1e-3
#: Smallest eigenvalue of Q_j = I − P_j for which pose j may be swapped out (below it j alone
#: carries a direction of X and the swap gains would cancel catastrophically).
Q_MIN = 1e-9
#: Relative improvement a swap must exceed.
SWAP_TOL = 1e-10
#: Column block of the wide products (cache-sized, as in core.selection).
_WIDE_BLOCK = 4096
METHODS = ("auto", "greedy", "exchange")


@dataclass(frozen=True, kw_only=True)
class ISelection(Outcome):
    """An I-optimal selection (work coordinates are invisible here: values are in mm²).

    Attributes
    ----------
    selected : int array (count,), candidate indices: the required ones first, then the others
        in pick order.
    variance_mm2 : ``tr(W X_S⁻¹)`` of the selection (I2), exact (no regularization).
    greedy_variance_mm2 : the same after the greedy phase.
    method : the method run.
    restarts : perturbation restarts run (auto).
    """

    selected: np.ndarray
    variance_mm2: float
    greedy_variance_mm2: float
    method: str
    restarts: int = 0


# ============================================================== set-up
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

    @classmethod
    def of(cls, U: np.ndarray, W: np.ndarray, X0: np.ndarray | None, count: int) -> WorkProblem:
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
        Ww = Cinv @ W @ Cinv.T
        X0w = Cinv @ X0 @ Cinv.T
        return cls.on(Uw, (Ww + Ww.T) * 0.5, (X0w + X0w.T) * 0.5)

    @classmethod
    def on(cls, U: np.ndarray, W: np.ndarray, X0: np.ndarray) -> WorkProblem:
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
        )

    def subset(self, idx: np.ndarray) -> WorkProblem:
        return WorkProblem.on(self.U[idx], self.W, self.X0)

    def gram(self, idx: np.ndarray) -> np.ndarray:
        rows = self.U[np.asarray(idx, dtype=int)].reshape(-1, self.U.shape[2])
        return rows.T @ rows

    def value(self, idx: np.ndarray, regularized: bool = True) -> float:
        """``tr(W X_S⁻¹)`` (I2), with or without δI; +inf when X_S is not positive definite."""
        X = (self.base if regularized else self.X0) + self.gram(idx)
        return trace_w_inv(self.W, X)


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
        self.f = float(np.sum(prob.W * self.K))
        c = np.linalg.cholesky(self.K)  # K = c cᵀ: P_i = ‖cᵀU_iᵀ‖², H_i = ‖BᵀK U_iᵀ‖²
        F = np.vstack([c.T, prob.B.T @ self.K])
        G = _matmul_wide(F, self.Ut_flat).reshape(-1, r, N)
        _syrk_cm(G[:L], self.P)
        _syrk_cm(G[L:], self.H)
        self.f_refresh = self.f
        self.updates = 0

    def add_gains(self) -> np.ndarray:
        """``f(X) − f(X + A_i)`` for every candidate (N,)."""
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
        self.f = float(np.sum(prob.W * self.K))
        if self.updates >= REFRESH or self.f < REFRESH_DROP * self.f_refresh:
            self.refresh()


def _syrk_cm(G: np.ndarray, out: np.ndarray) -> None:
    """``out[a, b] = Σ_k G[k, a] G[k, b]`` for G (k, r, N), out (r, r, N), symmetric."""
    r = G.shape[1]
    for a in range(r):
        v = np.einsum("kn,kbn->bn", G[:, a], G[:, a:])
        out[a, a:] = v
        out[a + 1 :, a] = v[1:]


# ============================================================== greedy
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


def greedy_i(
    prob: WorkProblem,
    count: int,
    start: np.ndarray,
    clock: _Clock,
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
    return np.array(selected, dtype=int)


# ============================================================== exchange
@dataclass
class _Outs:
    """The swap-out side of one exchange iteration (m free selected poses j).

    ``R`` (L, 3 m r) holds ``[K U_jᵀZ_j | KWK U_jᵀZ_j | K U_jᵀZ_j T_j]`` for all j side by side,
    so one product ``U_i R`` gives every pair's Y, Ŷ and Y T_j.
    """

    ok: np.ndarray  # (m,) Q_j safely positive definite (else Z_j = I, see _pair_gains)
    rem: np.ndarray  # (m,) f(X − A_j) − f(X), +inf where not ok
    R: np.ndarray  # (L, 3 m r)
    P: np.ndarray  # (m, r, r) P_j
    H: np.ndarray  # (m, r, r) H_j

    @classmethod
    def of(cls, state: IState, out: np.ndarray) -> _Outs:
        prob = state.prob
        m, r = out.size, prob.U.shape[1]
        eye = np.eye(r)
        P = state.P[:, :, out].transpose(2, 0, 1)
        H = state.H[:, :, out].transpose(2, 0, 1)
        Q = eye - (P + P.transpose(0, 2, 1)) * 0.5
        e, V = np.linalg.eigh(Q)
        ok = e[:, 0] > Q_MIN
        Z = np.where(ok[:, None, None], V / np.sqrt(np.where(ok[:, None], e, 1.0))[:, None, :], eye)
        T = np.matmul(Z.transpose(0, 2, 1), np.matmul(H, Z))  # (m, r, r)
        rem = np.where(ok, np.trace(T, axis1=1, axis2=2), np.inf)
        Uz = np.matmul(Z.transpose(0, 2, 1), prob.U[out])  # (m, r, L): Z_jᵀ U_j
        KUz = state.K @ Uz.reshape(m * r, -1).T  # (L, m r)
        MUz = state.K @ (prob.W @ KUz)
        KUzT = np.matmul(KUz.reshape(-1, m, r).transpose(1, 0, 2), T).transpose(1, 0, 2)
        R = np.hstack([KUz, MUz, KUzT.reshape(-1, m * r)])
        return cls(ok, rem, np.ascontiguousarray(R), P, H)


def _inv_cm(P: np.ndarray) -> np.ndarray:
    """``(I + P_n)⁻¹`` stacked (N, r, r) for P component-major (r, r, N)."""
    return np.linalg.inv(np.eye(P.shape[0])[None] + P.transpose(2, 0, 1))


def _pair_gains(
    state: IState, block: np.ndarray, g: np.ndarray, outs: _Outs, floor: float
) -> tuple[np.ndarray, np.ndarray]:
    """Exact swap improvements ``f(X) − f(X + A_i − A_j)`` for i in block, j out (c, m), and
    their upper bounds (c, m); pairs whose bound is ≤ ``floor`` (and outs that may not leave)
    get −inf.

    The bound ``g_i + tr(S_i⁻¹(YŶᵀ + ŶYᵀ + Y T_j Yᵀ)) − rem_j``, ``S_i = I + P_i``, replaces
    ``(S_i + YYᵀ)⁻¹`` by ``S_i⁻¹`` (⪰ it; the H term is PSD); it needs two products for all
    pairs: ``U_i [KUz | MUz | KUzT]`` and ``S_i⁻¹U_i KUz``.

    A j whose removal alone would leave X singular (Q_j not safely positive definite: a
    saturated design, M·r close to L) has no finite rem_j; its pairs are evaluated exactly by
    the 2r Woodbury identity ``f − f' = tr(G⁻¹ V KWK Vᵀ)``, ``V = [U_i; U_j]``,
    ``G = diag(I, −I) + V K Vᵀ`` (non-singular, as X + A_i − A_j ⪰ δI), with Z_j = I.
    """
    U = state.prob.U
    _, r, L = U.shape
    c, m = block.size, outs.rem.size
    Ub = U[block]  # (c, r, L)
    Sinv = _inv_cm(state.P[:, :, block])  # (c, r, r)
    SUb = np.matmul(Sinv, Ub).reshape(c * r, L)
    YY = Ub.reshape(c * r, L) @ outs.R  # (c r, 3 m r)
    mr = m * r
    Y, Yh, YT = YY[:, :mr], YY[:, mr : 2 * mr], YY[:, 2 * mr :]
    SY = SUb @ outs.R[:, :mr]
    inter = (SY * (2.0 * Yh + YT)).reshape(c, r, m, r).sum(axis=(1, 3))
    upper = np.where(outs.ok[None, :], g[:, None] + inter - outs.rem[None, :], np.inf)
    gains = np.full((c, m), -np.inf)
    live = np.flatnonzero((upper > floor) & outs.ok[None, :])
    if not outs.ok.all():
        _saturated_pairs(state, block, Y, Yh, outs, gains)
    if live.size:
        i, j = np.divmod(live, m)
        pick = (
            i[:, None, None],
            np.arange(r)[None, :, None],
            j[:, None, None],
            np.arange(r)[None, None, :],
        )
        Yl = Y.reshape(c, r, m, r)[pick]  # (p, r, r)
        Yhl = Yh.reshape(c, r, m, r)[pick]
        YTl = YT.reshape(c, r, m, r)[pick]
        Pn = np.eye(r) + state.P[:, :, block[i]].transpose(2, 0, 1)
        Pn = Pn + np.matmul(Yl, Yl.transpose(0, 2, 1))
        cross = np.matmul(Yl, Yhl.transpose(0, 2, 1))
        Hn = state.H[:, :, block[i]].transpose(2, 0, 1) + cross + cross.transpose(0, 2, 1)
        Hn = Hn + np.matmul(YTl, Yl.transpose(0, 2, 1))
        add = np.trace(np.linalg.solve(Pn, Hn), axis1=1, axis2=2)
        gains.flat[live] = add - outs.rem[j]
    return gains, upper


def _saturated_pairs(
    state: IState,
    block: np.ndarray,
    Y: np.ndarray,
    Yh: np.ndarray,
    outs: _Outs,
    gains: np.ndarray,
) -> None:
    """Exact swap gains into ``gains`` for the outs j that are not ``ok`` (2r Woodbury)."""
    r = state.prob.U.shape[1]
    c, m = gains.shape
    bad = np.flatnonzero(~outs.ok)
    Yr = Y.reshape(c, r, m, r)[:, :, bad].transpose(0, 2, 1, 3)  # P_ij (c, b, r, r)
    Yhr = Yh.reshape(c, r, m, r)[:, :, bad].transpose(0, 2, 1, 3)  # H_ij
    b = bad.size
    G = np.empty((c, b, 2 * r, 2 * r))
    G[:, :, :r, :r] = (np.eye(r) + state.P[:, :, block].transpose(2, 0, 1))[:, None]
    G[:, :, :r, r:] = Yr
    G[:, :, r:, :r] = Yr.transpose(0, 1, 3, 2)
    G[:, :, r:, r:] = (outs.P[bad] - np.eye(r))[None]
    Hm = np.empty_like(G)
    Hm[:, :, :r, :r] = state.H[:, :, block].transpose(2, 0, 1)[:, None]
    Hm[:, :, :r, r:] = Yhr
    Hm[:, :, r:, :r] = Yhr.transpose(0, 1, 3, 2)
    Hm[:, :, r:, r:] = outs.H[bad][None]
    gains[:, bad] = np.trace(np.linalg.solve(G, Hm), axis1=2, axis2=3)


@dataclass
class _Exchanged:
    selected: np.ndarray
    value: float
    swaps: int
    status: Status


def exchange_i(
    prob: WorkProblem,
    selected: np.ndarray,
    n_fixed: int,
    clock: _Clock,
    max_swaps: int = MAX_SWAPS,
) -> _Exchanged:
    """Fedorov exchange on (I2) until no single swap improves (a 1-exchange local optimum),
    the time limit or ``max_swaps``; ``selected[:n_fixed]`` are never swapped out.

    Each iteration first evaluates a shortlist (the :data:`SHORTLIST` best adders now, and the
    :data:`SHORTLIST` best candidates of the last full pass) against every free selected pose
    and applies its best improving swap. When none improves, a full pass evaluates every
    candidate (bound first, exact where the bound allows an improvement), applies the best swap
    found, and re-ranks all candidates by their best swap for the next shortlists.
    """
    N, r, L = prob.U.shape
    sel = np.array(selected, dtype=int)
    state = IState(prob, sel)
    free_pos = np.arange(n_fixed, sel.size)
    swaps = 0
    status: Status = "converged"
    if free_pos.size == 0 or sel.size >= N:
        return _Exchanged(sel, prob.value(sel), 0, status)
    in_sel = np.zeros(N, dtype=bool)
    chunk = max(SHORTLIST, CHUNK_ELEMENTS // (free_pos.size * r * r * 4))
    score = np.full(N, -np.inf)  # each candidate's best swap at the last full pass
    while True:
        if clock.over():
            status = "time_limit"
            break
        if swaps >= max_swaps:
            status = "iteration_limit"
            break
        in_sel[:] = False
        in_sel[sel] = True
        out = sel[free_pos]
        m = out.size
        outs = _Outs.of(state, out)
        g = np.where(in_sel, -np.inf, state.add_gains())
        n_avail = N - sel.size
        tol = SWAP_TOL * max(state.f, 1e-300)
        k = min(SHORTLIST, n_avail)
        short = np.argpartition(-g, k - 1)[:k] if k < N else np.flatnonzero(~in_sel)
        if np.isfinite(score).any():
            s_avail = np.where(in_sel, -np.inf, score)
            short = np.union1d(short, np.argpartition(-s_avail, k - 1)[:k])
            short = short[~in_sel[short]]
        gains, _ = _pair_gains(state, short, g[short], outs, tol)
        best_pair = None
        kk = int(np.argmax(gains))
        if gains.flat[kk] > tol:
            best_pair = (int(short[kk // m]), int(kk % m))
        elif not clock.over():  # full pass: every candidate, best swap overall, new ranking
            avail = np.flatnonzero(~in_sel)
            best_gain = tol
            score[:] = -np.inf
            for lo in range(0, avail.size, chunk):
                block = avail[lo : lo + chunk]
                gb, ub = _pair_gains(state, block, g[block], outs, tol)
                score[block] = np.where(outs.ok[None, :], ub, -np.inf).max(axis=1)
                kb = int(np.argmax(gb))
                if gb.flat[kb] > best_gain:
                    best_gain = float(gb.flat[kb])
                    best_pair = (int(block[kb // m]), int(kb % m))
                if clock.over():
                    break
        if best_pair is None:
            if clock.hit:
                status = "time_limit"
            break
        i_in, pos = best_pair
        j_out = int(sel[free_pos[pos]])
        sel[free_pos[pos]] = i_in
        score[i_in] = -np.inf
        state.update(i_in, j_out)
        swaps += 1
    return _Exchanged(sel, prob.value(sel), swaps, status)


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
    clock: _Clock,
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
        if res.value < best_value * (1.0 - SWAP_TOL):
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
    W: np.ndarray,
    count: int,
    *,
    prior: np.ndarray | None = None,
    method: str = "auto",
    required: np.ndarray | None = None,
    time_limit_s: float | None = None,
    seed: int | None = None,
    restarts: int | None = None,
    z: np.ndarray | None = None,
) -> ISelection:
    """Choose ``count`` candidates minimizing the predicted work-pose variance (I2).

    Parameters
    ----------
    U : array (N, r, L), whitened candidate blocks (zero-padded rows).
    W : array (L, L), the work matrix (:func:`core.task_space.work_matrix`), mm² per unit².
    count : M, poses to select (required ones included).
    prior : X0 (L, L), information of poses already measured (default 0).
    method : ``"auto"``, ``"greedy"`` or ``"exchange"`` (greedy, then exchange).
    required : candidate indices that must be selected.
    time_limit_s : wall-clock limit; on it the best selection so far is returned
        (status ``"time_limit"``; the first ``count`` picks are always completed).
    seed : seed of the restarts (same seed, same result).
    restarts : perturbation restarts of ``auto`` (default :data:`DEFAULT_RESTARTS`).
    z : relaxed weights (N,) of :func:`core.i_bound.i_bound`, used by ``auto`` for a rounded
        start, randomized roundings and the restarts' pool.

    Raises
    ------
    SelectionError
        method, count, required or restarts out of range; the candidates and the prior do not
        identify the parameters.
    """
    clock = _Clock(time_limit_s)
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
    prob = WorkProblem.of(U, np.asarray(W, dtype=float), prior, int(count))
    rng = np.random.default_rng(seed)
    swaps = n_restarts = 0
    status: Status = "converged"
    sel = greedy_i(prob, count, req, clock)
    greedy_value = prob.value(sel, regularized=False)
    if method != "greedy":
        res = exchange_i(prob, sel, req.size, clock)
        swaps += res.swaps
        status = res.status
        sel = res.selected
    if method == "auto":
        value = prob.value(sel)
        if z is not None and not clock.over():
            start = round_largest(np.asarray(z, dtype=float), count, req)
            if set(start.tolist()) != set(sel.tolist()):
                guided = exchange_i(prob, start, req.size, clock)
                swaps += guided.swaps
                if guided.value < value * (1.0 - SWAP_TOL):
                    sel, value = guided.selected, guided.value
        pool = _pool(prob, sel, z, count)
        sub = prob.subset(pool)
        where = np.full(N, -1)
        where[pool] = np.arange(pool.size)
        sel_sub, n_restarts, s = _restarts(
            sub, where[sel], req.size, count, restarts, clock, rng, None if z is None else z[pool]
        )
        swaps += s
        sel = pool[sel_sub]
        if pool.size < N and not clock.over():
            final = exchange_i(prob, sel, req.size, clock)
            swaps += final.swaps
            sel = final.selected
    if clock.hit:
        status = "time_limit"
    req_set = set(req.tolist())
    sel = np.concatenate([req, np.array([i for i in sel if i not in req_set], dtype=int)])
    variance = prob.value(sel, regularized=False)
    warnings: tuple[str, ...] = ()
    if not math.isfinite(variance):
        warnings = (
            "the selected poses (with the measured ones) do not identify every parameter; the "
            "predicted figure is infinite",
        )
    return ISelection(
        selected=sel,
        variance_mm2=variance,
        greedy_variance_mm2=greedy_value,
        method=method,
        restarts=n_restarts,
        status=status,
        message=_MESSAGES[status],
        iterations=swaps,
        elapsed_s=clock.elapsed(),
        warnings=warnings,
    )


_MESSAGES = {
    "converged": "no single swap improves the selection (1-exchange local optimum)",
    "time_limit": "stopped at the time limit; the best selection so far is returned",
    "iteration_limit": "stopped at the swap cap; the best selection so far is returned",
}
