"""The fast D kernels: the incremental state ``P_ii = U_i X⁻¹ U_iᵀ`` and greedy/exchange on it.

Greedy D uses the matrix determinant lemma ``ln det(X + UᵀU) = ln det X + ln det(I_r + U X⁻¹
Uᵀ)`` with every ``P_ii`` kept current by a rank-r Woodbury update per pick (O(N r² L), no
determinant per candidate). Exchange D evaluates ``det(X + A_i − A_j)/det X = det(I + P_ii) ·
det(I − P_jj + P_ijᵀ(I + P_ii)⁻¹P_ij)``, best adders first and then, only when none of them
improves, every other candidate, so it stops at a true 1-exchange local optimum (pairs whose
upper bound ``ln det(I + P_ii) + ln det(I − P_jj) + ‖U_i X⁻¹U_jᵀZ_j‖²_F``,
``Z_jZ_jᵀ = (I − P_jj)⁻¹``, rules out an improvement are not evaluated exactly).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from core.selection.budget import Clock, ExchangeOutcome
from core.selection.criteria import D_TOLERANCE
from core.selection.linalg import gram, logdet_batch, logdet_spd
from core.vocabulary import Status

#: Best adders evaluated first in each D exchange iteration.
SHORTLIST = 96
#: Pair-matrix elements evaluated per chunk of candidates (memory of one chunk ≈ 3 MB).
CHUNK_ELEMENTS = 400_000
_DPOTRF = scipy.linalg.get_lapack_funcs("potrf", (np.zeros(1),))
_DPOTRI = scipy.linalg.get_lapack_funcs("potri", (np.zeros(1),))
#: Margin (log units) below the tolerance before the swap-gain bound prunes a pair: the bound
#: holds exactly, the margin covers rounding (gains are O(0.01–1) in work coordinates).
_BOUND_MARGIN = 1e-6
#: Smallest eigenvalue of ``Q_j = I − P_jj`` for which the swap gains are computed in the
#: coordinates ``Z_j`` with ``Z_jZ_jᵀ = Q_j⁻¹`` (see :class:`_Outs`).
_Q_MIN = 1e-10


#: Column block of :func:`_matmul_wide`.
_WIDE_BLOCK = 4096


def _matmul_wide(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """``A @ B`` for a short A (p × L) and a very wide B (L × n), in column blocks of B.

    Measured about 2× faster than one call for p = 3–27, L = 27, n = 30,000 (single-threaded
    OpenBLAS): each block's output stays in cache.
    """
    out = np.empty((A.shape[0], B.shape[1]))
    for lo in range(0, B.shape[1], _WIDE_BLOCK):
        np.matmul(A, B[:, lo : lo + _WIDE_BLOCK], out=out[:, lo : lo + _WIDE_BLOCK])
    return out


def _inv_spd_small(X: np.ndarray) -> np.ndarray:
    """``X⁻¹`` of a small SPD matrix by LAPACK potrf/potri (no wrapper overhead), symmetric.

    Raises ``np.linalg.LinAlgError`` when X is not positive definite.
    """
    c, info = _DPOTRF(X, lower=1, clean=1)
    if info != 0:
        raise np.linalg.LinAlgError("matrix is not positive definite")
    inv, info = _DPOTRI(c, lower=1)
    if info != 0:
        raise np.linalg.LinAlgError("matrix is not positive definite")
    low = np.tril(inv)
    return low + np.tril(inv, -1).T


def _cholesky_cm(S: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Cholesky factors of SPD matrices stored component-major, S (r, r, ...) = R Rᵀ.

    Returns R (r, r, ...) lower (entries above the diagonal undefined) and ``ln det S`` (...)
    (−inf where a pivot is not positive). The loops run over the r² entries, each a vector
    operation over all matrices.
    """
    r = S.shape[0]
    R = np.empty_like(S)
    logdet = np.zeros(S.shape[2:])
    ok = np.ones(S.shape[2:], dtype=bool)
    for j in range(r):
        d = S[j, j] - np.sum(R[j, :j] ** 2, axis=0) if j else S[j, j].copy()
        ok &= d > 0
        d = np.where(d > 0, d, 1.0)
        logdet += np.log(d)
        R[j, j] = np.sqrt(d)
        for i in range(j + 1, r):
            off = S[i, j] - np.sum(R[i, :j] * R[j, :j], axis=0) if j else S[i, j]
            R[i, j] = off / R[j, j]
    return R, np.where(ok, logdet, -np.inf)


def _logdet_sym(S: np.ndarray) -> np.ndarray:
    """``ln det`` of symmetric matrices stored component-major, S (r, r, ...) → (...).

    Closed forms for r ≤ 3 (−inf where det ≤ 0), Cholesky pivots otherwise (−inf where not
    positive definite); for the positive definite matrices of the D kernels the two agree.
    """
    r = S.shape[0]
    if r > 3:
        return _cholesky_cm(S)[1]
    if r == 1:
        det = S[0, 0]
    elif r == 2:
        det = S[0, 0] * S[1, 1] - S[0, 1] * S[0, 1]
    else:
        a, b, c = S[0, 0], S[1, 1], S[2, 2]
        d, e, f = S[0, 1], S[1, 2], S[0, 2]
        det = a * (b * c - e * e) - d * (d * c - e * f) + f * (d * e - b * f)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(det > 0, np.log(np.where(det > 0, det, 1.0)), -np.inf)


class _DState:
    """X = δI + Σ_S A_i, X⁻¹ (fresh from Cholesky) and every candidate's ``P_ii = U_i X⁻¹ U_iᵀ``.

    ``P`` (r, r, N), component-major, is kept up to date by low-rank updates (Woodbury): after
    ``X += VᵀDV`` with ``V`` (k × L), ``P_ii ← P_ii − B_i G⁻¹ B_iᵀ``, ``B_i = U_i X⁻¹ Vᵀ``,
    ``G = D + V X⁻¹ Vᵀ``; one (k × L)(L × r N) product per update instead of N r L² for a
    recomputation. ``P`` is recomputed from scratch every :attr:`REFRESH` updates against drift.
    """

    #: Updates between recomputations of P from scratch (drift of the Woodbury updates).
    REFRESH = 16

    def __init__(self, U: np.ndarray, Ut: np.ndarray, selected: np.ndarray, delta: float) -> None:
        self.U = U  # (N, r, L): rows of chosen candidates
        self.Ut = Ut  # (L, r, N): streaming products over all candidates
        self.Ut_flat = Ut.reshape(Ut.shape[0], -1)
        self.delta = delta
        self.X = delta * np.eye(U.shape[2]) + gram(U, selected)
        self.P = np.empty((U.shape[1], U.shape[1], U.shape[0]))
        self.refresh()

    def refresh(self) -> None:
        """``X⁻¹`` and ``P_ii = Σ_lm U_i[a,l] X⁻¹[l,m] U_i[b,m]`` from scratch."""
        self.Xinv = _inv_spd_small(self.X)
        L, r, N = self.Ut.shape
        W = _matmul_wide(self.Xinv, self.Ut_flat).reshape(L, r, N)
        for a in range(r):  # upper triangle, mirrored: P stays exactly symmetric
            v = np.einsum("ln,lbn->bn", W[:, a], self.Ut[:, a:])
            self.P[a, a:] = v
            self.P[a + 1 :, a] = v[1:]
        self.updates = 0

    def update(self, add: int | None, remove: int | None) -> None:
        blocks, signs = [], []
        for idx, sign in ((add, 1.0), (remove, -1.0)):
            if idx is not None:
                blocks.append(self.U[idx])
                signs.append(np.full(self.U.shape[1], sign))
        V = np.concatenate(blocks)  # (k, L)
        D = np.concatenate(signs)
        XiVt = self.Xinv @ V.T  # (L, k)
        G = np.diag(D) + V @ XiVt  # D⁻¹ = D
        # G⁻¹ = Q diag(1/λ) Qᵀ (G is indefinite for a swap): P_ii −= Σ_k (1/λ_k) c_k c_kᵀ with
        # c = B_i Q; C (k, r, N) = (X⁻¹VᵀQ)ᵀ Uᵀ in one product, then per entry (a, b ≥ a) a
        # contraction over k of contiguous length-N rows.
        lam, Q = np.linalg.eigh((G + G.T) * 0.5)
        k = lam.size
        L, r, N = self.Ut.shape
        C = _matmul_wide((XiVt @ Q).T, self.Ut_flat).reshape(k, r, N)
        Cw = C / lam[:, None, None]
        for a in range(r):
            v = np.einsum("kn,kbn->bn", Cw[:, a], C[:, a:])
            self.P[a, a:] -= v
            self.P[a + 1 :, a] -= v[1:]
        self.X = self.X + V.T @ (D[:, None] * V)
        self.X = (self.X + self.X.T) * 0.5
        self.updates += 1
        if self.updates >= self.REFRESH:
            self.refresh()
        else:
            self.Xinv = _inv_spd_small(self.X)

    def add_gains(self) -> np.ndarray:
        """``ln det(I + P_ii)`` for every candidate (N,)."""
        r = self.P.shape[0]
        return _logdet_sym(self.P + np.eye(r)[:, :, None])

    def value(self) -> float:
        return logdet_spd(self.X)


def _greedy_d(
    U: np.ndarray,
    Ut: np.ndarray,
    count: int,
    start: list[int],
    available: np.ndarray,
    clock: Clock,
    delta: float,
) -> np.ndarray:
    """Greedy D: each step adds ``argmax ln det(I + P_ii)`` (determinant lemma), with every
    ``P_ii`` updated per pick by a rank-r Woodbury step (O(N r² L)).

    (A lazy variant — stale gains are upper bounds since ln det(δI + Σ_S A_i) is submodular —
    was measured slower here: one pick lowers many gains at once.)
    """
    state = _DState(U, Ut, np.array(start, dtype=int), delta)
    selected = list(start)
    avail = available.copy()
    while len(selected) < count:
        gains = np.where(avail, state.add_gains(), -np.inf)
        if clock.over():  # fill the rest at once by the current gains
            need = count - len(selected)
            pick = np.argsort(-gains, kind="stable")[:need]
            selected.extend(int(i) for i in pick)
            break
        best = int(np.argmax(gains))
        selected.append(best)
        avail[best] = False
        if len(selected) < count:
            state.update(best, None)
        if clock.progress.due():
            clock.progress.tick(len(selected) / count)
    return np.array(selected, dtype=int)


def _pair_gains_d(
    state: _DState, block: np.ndarray, ld_i: np.ndarray, outs: _Outs, floor: float
) -> np.ndarray:
    """Exact D swap gains ``ln det(X + A_i − A_j) − ln det X`` for i in block, j out (c, m);
    pairs whose gain is certainly ≤ ``floor`` are reported as −inf.

    ``det(X + A_i − A_j)/det X = det(I + P_ii) · det(Q_j) · det(I + F_ij)`` (the 2r × 2r
    determinant by its Schur complement, then the determinant lemma) with ``Q_j = I − P_jj =
    Z_j⁻ᵀZ_j⁻¹``, ``F_ij = Y_ijᵀ(I + P_ii)⁻¹Y_ij`` and ``Y_ij = U_i X⁻¹ U_jᵀ Z_j`` (one product
    for all pairs). As F ⪰ 0 and ``(I + P_ii)⁻¹ ⪯ I``, ``ln det(I + F) ≤ tr F ≤ ‖Y_ij‖²_F``: a
    tight upper bound for the many pairs that barely interact, so only pairs with
    ``ln det(I + P_ii) + ln det Q_j + ‖Y_ij‖²_F > floor`` are evaluated exactly.
    ``ld_i`` is ``ln det(I + P_ii)`` of the block (c,). (A j whose Q_j is not safely positive
    definite is evaluated without the Z_j transformation, see :class:`_Outs`.)
    """
    U = state.U
    _, r, L = U.shape
    c, m = block.size, outs.m
    Y = (U[block].reshape(c * r, L) @ outs.XiUz).reshape(c, r, r, m)  # Y[i, a, s, j]
    upper = ld_i[:, None] + outs.bound_q[None, :] + np.einsum("iasj,iasj->ij", Y, Y)
    gains = np.full((c, m), -np.inf)
    live = np.flatnonzero(upper > floor - _BOUND_MARGIN)
    if live.size:  # few pairs: small stacked products are fine here
        i, j = np.divmod(live, m)
        Yl = Y[i, :, :, j]  # (p, r, r)
        Pi = np.eye(r) + state.P[:, :, block[i]].transpose(2, 0, 1)
        F = np.matmul(Yl.transpose(0, 2, 1), np.linalg.solve(Pi, Yl))
        S = outs.Qt[j] + (F + F.transpose(0, 2, 1)) * 0.5
        gains.flat[live] = ld_i[i] + outs.ld_q[j] + logdet_batch(S)
    return gains


@dataclass
class _Outs:
    """The swap-out side of one exchange iteration: the m free selected poses j.

    ``XiUz`` (L, r m): ``X⁻¹(Z_jᵀU_j)ᵀ`` with ``Z_j Z_jᵀ = Q_j⁻¹``, ``Q_j = I − P_jj`` (≻ 0 as
    X − A_j ⪰ δI); ``Qt`` (m, r, r): ``Z_jᵀQ_jZ_j`` (= I); ``ld_q`` (m,): ``ln det Q_j``, and
    ``bound_q`` (m,) the same. Should rounding leave some Q_j not safely positive definite
    (λ_min ≤ :data:`_Q_MIN`, only in near-singular designs), that j gets ``Z_j = I``,
    ``Qt_j = Q_j``, ``ld_q = 0`` and ``bound_q = −tr P_jj`` (as ``ln det S ≤ tr(S − I)``): its
    gains are then ``ln det(Q_j + T_ij)`` directly, as without the transformation.
    """

    m: int
    XiUz: np.ndarray
    Qt: np.ndarray
    ld_q: np.ndarray
    bound_q: np.ndarray

    @classmethod
    def of(cls, state: _DState, out: np.ndarray) -> _Outs:
        _, r, L = state.U.shape
        eye = np.eye(r)
        P = state.P[:, :, out].transpose(2, 0, 1)  # (m, r, r)
        Q = eye - (P + P.transpose(0, 2, 1)) * 0.5
        e, V = np.linalg.eigh(Q)
        safe = e[:, 0] > _Q_MIN
        es = np.where(safe[:, None], e, 1.0)
        Z = np.where(safe[:, None, None], V / np.sqrt(es)[:, None, :], eye)
        Qt = np.where(safe[:, None, None], eye, Q)
        ld_q = np.where(safe, np.sum(np.log(es), axis=1), 0.0)
        bound_q = np.where(safe, ld_q, -np.trace(P, axis1=1, axis2=2))
        Uz = np.matmul(Z.transpose(0, 2, 1), state.U[out])  # (m, r, L)
        XiUz = state.Xinv @ Uz.transpose(2, 1, 0).reshape(L, -1)
        return cls(out.size, XiUz, Qt, ld_q, bound_q)


def _stable_top(g: np.ndarray, k: int) -> np.ndarray:
    """``np.argsort(-g, kind="stable")[:k]`` without sorting all of g (ties included).

    The prefix holds only values ≥ v, the k-th largest; all of those, taken in index order and
    sorted stably, are ordered exactly as in the full stable sort.
    """
    if k >= g.size:
        return np.argsort(-g, kind="stable")[:k]
    v = g[np.argpartition(-g, k - 1)[:k]].min()
    sub = np.flatnonzero(g >= v)
    return sub[np.argsort(-g[sub], kind="stable")][:k]


def _exchange_d(
    U: np.ndarray,
    Ut: np.ndarray,
    selected: np.ndarray,
    n_fixed: int,
    clock: Clock,
    delta: float,
    max_swaps: int,
) -> ExchangeOutcome:
    """Fedorov exchange for D: apply an improving swap (exact rank-2r gains) until none exists.

    Each iteration first evaluates the :data:`SHORTLIST` best adders (largest
    ``ln det(I + P_ii)``) against every free selected pose and applies the best improving swap;
    only when none improves are all other candidates evaluated (in chunks, best adders first,
    applying the best swap of the first chunk that improves). It stops when no candidate at all
    gives an improving swap, i.e. at a local optimum of the full 1-exchange neighbourhood.

    Pairs whose upper bound (:func:`_pair_gains_d`) shows that they cannot improve are not
    evaluated exactly; the best improving pair of a chunk is the same either way.
    """
    N, r, L = U.shape
    sel = np.array(selected, dtype=int)
    state = _DState(U, Ut, sel, delta)
    swaps = 0
    status: Status = "converged"
    free_pos = np.arange(n_fixed, sel.size)
    if free_pos.size == 0 or sel.size >= N:
        return ExchangeOutcome(sel, state.value(), 0, status)
    in_sel = np.zeros(N, dtype=bool)
    chunk = max(SHORTLIST, CHUNK_ELEMENTS // (free_pos.size * r * r))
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
        k_short = min(SHORTLIST, n_avail)
        short = np.argpartition(-g, k_short - 1)[:k_short] if k_short < N else np.arange(N)
        short = short[np.argsort(-g[short], kind="stable")]
        tol = D_TOLERANCE * max(1.0, abs(state.value()))
        best_pair = None
        gains = _pair_gains_d(state, short, g[short], outs, tol)
        k = int(np.argmax(gains))
        if gains.flat[k] > tol:
            best_pair = (int(short[k // m]), int(k % m))
        if best_pair is None and n_avail > k_short and not clock.over():
            # The full pass: every other candidate, best adders first, in chunks of `chunk`.
            # Most passes stop within a chunk or two: sort only a head of the order first.
            order = _stable_top(g, min(n_avail, k_short + 2 * chunk))
            for lo in range(k_short, n_avail, chunk):
                if lo + chunk > order.size and order.size < n_avail:
                    order = np.argsort(-g, kind="stable")[:n_avail]
                block = order[lo : lo + chunk]
                gains = _pair_gains_d(state, block, g[block], outs, tol)
                k = int(np.argmax(gains))
                if gains.flat[k] > tol:  # the best swap of the first chunk that improves
                    best_pair = (int(block[k // m]), int(k % m))
                    break
                if clock.over():
                    break
        if best_pair is None:
            if clock.hit:
                status = "time_limit"
            break
        i_in, pos = best_pair
        j_out = int(sel[free_pos[pos]])
        sel[free_pos[pos]] = i_in
        state.update(i_in, j_out)
        swaps += 1
        clock.progress.swapped()
        if clock.progress.due():
            clock.progress.offer(state.value(), sel)
    return ExchangeOutcome(sel, logdet_spd(delta * np.eye(L) + gram(U, sel)), swaps, status)
