"""Fedorov exchange for the task-space kernels: exact rank-2r swap gains, bound-screened.

Removing j: ``f(X − A_j) = f(X) + rem_j`` with ``rem_j = tr(Q_j⁻¹ H_j)`` (I) or
``−ln det Q_j`` (D), ``Q_j = I − P_j = Z_j⁻ᵀZ_j⁻¹``. Then adding i at ``X − A_j``:
``P_i ← P_i + YYᵀ``, ``H_i ← H_i + YŶᵀ + ŶYᵀ + Y T_j Yᵀ`` with ``Y = U_i K U_jᵀ Z_j``,
``Ŷ = U_i K W K U_jᵀ Z_j``, ``T_j = Z_jᵀ H_j Z_j`` (every pair from one product), and the add
formula of :mod:`core.i_state`. Upper bounds (replacing ``(S_i + YYᵀ)⁻¹`` by ``S_i⁻¹``,
``S_i = I + P_i``; for D ``ln det(S + F) ≤ ln det S + tr(S⁻¹F)``) screen the pairs, so only
those that may improve are evaluated exactly.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from core.i_state import IState, WorkProblem
from core.selection.budget import Clock
from core.vocabulary import Status

#: Best adders evaluated against every free selected pose first in each exchange iteration.
SHORTLIST = 64
#: Cap on accepted swaps per exchange run.
MAX_SWAPS = 10_000
#: Pair-matrix elements evaluated per chunk of the full exchange pass.
CHUNK_ELEMENTS = 2_000_000
#: Smallest eigenvalue of Q_j = I − P_j for which rem_j is used (below it j alone carries a
#: direction of X: its pairs are evaluated by the 2r Woodbury identity instead).
Q_MIN = 1e-9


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
        Uz = np.matmul(Z.transpose(0, 2, 1), prob.U[out])  # (m, r, L): Z_jᵀ U_j
        KUz = state.K @ Uz.reshape(m * r, -1).T  # (L, m r)
        if prob.criterion == "D":  # rem_j = −ln det Q_j; the pairs need Y only
            rem = np.where(ok, -np.sum(np.log(np.where(ok[:, None], e, 1.0)), axis=1), np.inf)
            return cls(ok, rem, np.ascontiguousarray(KUz), P, H)
        T = np.matmul(Z.transpose(0, 2, 1), np.matmul(H, Z))  # (m, r, r)
        rem = np.where(ok, np.trace(T, axis1=1, axis2=2), np.inf)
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
    YY = Ub.reshape(c * r, L) @ outs.R  # (c r, 3 m r), D: (c r, m r)
    mr = m * r
    if state.prob.criterion == "D":
        return _pair_gains_d(state, block, g, outs, floor, YY, SUb @ outs.R)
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


def _pair_gains_d(
    state: IState,
    block: np.ndarray,
    g: np.ndarray,
    outs: _Outs,
    floor: float,
    Y: np.ndarray,
    SY: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """D swap gains ``ln det(X + A_i − A_j) − ln det X = ln det(S_i + YYᵀ) + ln det Q_j`` with
    the bound ``ln det S_i + tr(S_i⁻¹YYᵀ) + ln det Q_j`` (ln det(S + F) ≤ ln det S + tr(S⁻¹F)).
    Saturated outs: ``ln((−1)^r det G)`` (determinant lemma on the 2r update)."""
    r = state.prob.U.shape[1]
    c, m = block.size, outs.rem.size
    inter = (SY * Y).reshape(c, r, m, r).sum(axis=(1, 3))
    upper = np.where(outs.ok[None, :], g[:, None] + inter - outs.rem[None, :], np.inf)
    gains = np.full((c, m), -np.inf)
    live = np.flatnonzero((upper > floor) & outs.ok[None, :])
    if not outs.ok.all():
        bad = np.flatnonzero(~outs.ok)
        Yr = Y.reshape(c, r, m, r)[:, :, bad].transpose(0, 2, 1, 3)
        G = np.empty((c, bad.size, 2 * r, 2 * r))
        G[:, :, :r, :r] = (np.eye(r) + state.P[:, :, block].transpose(2, 0, 1))[:, None]
        G[:, :, :r, r:] = Yr
        G[:, :, r:, :r] = Yr.transpose(0, 1, 3, 2)
        G[:, :, r:, r:] = (outs.P[bad] - np.eye(r))[None]
        sign, ld = np.linalg.slogdet(G)
        gains[:, bad] = np.where(sign * (-1.0) ** r > 0, ld, -np.inf)
    if live.size:
        i, j = np.divmod(live, m)
        pick = (
            i[:, None, None],
            np.arange(r)[None, :, None],
            j[:, None, None],
            np.arange(r)[None, None, :],
        )
        Yl = Y.reshape(c, r, m, r)[pick]
        Pn = np.eye(r) + state.P[:, :, block[i]].transpose(2, 0, 1)
        Pn = Pn + np.matmul(Yl, Yl.transpose(0, 2, 1))
        sign, ld = np.linalg.slogdet(Pn)
        gains.flat[live] = np.where(sign > 0, ld, -np.inf) - outs.rem[j]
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
    clock: Clock,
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
        tol = prob.tolerance(state.f)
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
        clock.progress.swapped()
        if clock.progress.due():
            clock.progress.offer(-state.f, sel)
    value = prob.value(sel)
    clock.progress.offer(-value, sel)
    return _Exchanged(sel, value, swaps, status)
