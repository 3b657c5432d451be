"""Pose selection: choose M of N candidate poses that maximize observability (issue 3).

Every candidate i with r_i measured rows (6, 3 or 1 by kind) contributes the information block
``A_i = U_iᵀU_i`` with ``U_i`` its r_i × L rows of E (identified columns, whitened by noise when
given); a selection S has ``X_S = Σ_{i∈S} A_i = E_Sᵀ E_S``. Criteria (larger is better):

* ``D``: ``ln det X_S`` (= 2L ln(√M · O1), the seed's eq. 16 at fixed M; scale-free);
* ``E``: ``λ_min(X_S)`` (= O3²);
* ``A``: ``−tr(X_S⁻¹)`` (the O5 family: ``1/O5 = Σ 1/σ_i`` bounds it, both fall with noise gain).

Algorithms (all vectorized over candidates; blocks padded to r = max r_i with zero rows):

* greedy: add the candidate with the best exact gain. D uses the matrix determinant lemma
  ``ln det(X + UᵀU) = ln det X + ln det(I_r + U X⁻¹ Uᵀ)`` with every ``P_ii = U_i X⁻¹ U_iᵀ``
  kept current by a rank-r Woodbury update per pick (O(N r² L), no determinant per candidate);
  A uses Woodbury
  ``tr((X+UᵀU)⁻¹) = tr X⁻¹ − tr((I + U X⁻¹Uᵀ)⁻¹ U X⁻² Uᵀ)``, E evaluates λ_min exactly on a
  shortlist ranked by the first-order increase ``vᵀA_iv``. While X_S is singular, X is
  regularized by δI (δ = 1e-7 of the mean design scale), which makes the first picks the ones that
  raise the rank — a sound start.
* exchange (Fedorov): swap a selected pose j out and a candidate i in while it improves,
  with exact rank-2r gains: D by ``det(X + A_i − A_j)/det X = det(I + P_ii) ·
  det(I − P_jj + P_ijᵀ(I + P_ii)⁻¹P_ij)`` (``P_ab = U_a X⁻¹ U_bᵀ``), A by the 2r Woodbury
  identity, E by λ_min directly. D evaluates the best adders first and then, only when none of
  them improves, every other candidate, so it stops at a true 1-exchange local optimum (pairs
  whose upper bound ``ln det(I + P_ii) + ln det(I − P_jj) + ‖U_i X⁻¹U_jᵀZ_j‖²_F``,
  ``Z_jZ_jᵀ = (I − P_jj)⁻¹``, rules out an improvement are not evaluated exactly); A and E
  screen pairs by the first-order (concavity) bound ``gain(i, j) ≤ t_i − t_j`` (A:
  ``t_i = tr(X⁻²A_i)``, E: ``t_i = vᵀA_iv``, E also evaluates only a shortlist). Repeats until
  no swap improves (or the time limit).
* relaxation (:mod:`core.relaxation`): the convex relaxation over 0 ≤ z ≤ 1, Σz = M gives a
  certified upper bound B on any selection's logdet; the largest z is rounded and polished.
* auto: greedy → exchange, then the relaxation bound (conic for N ≤ 60, else first-order), a
  relaxation-guided start (round, exchange), and :data:`DEFAULT_RESTARTS` seeded restarts on a
  pool (the selection, the relaxation's support, the largest leverages): alternately a
  perturbation (drop 20 % of S, refill greedily, exchange) and a randomized rounding of z
  (Gumbel top-M), keeping the best; a final exchange over all candidates polishes it.

Identifiable parameters are computed over all candidates first (:func:`core.identifiability.
identify`); the D work is done in whitened coordinates ``A_i → C⁻¹A_iC⁻ᵀ`` with
``CCᵀ = (M/N) Σ_all A_i`` (logdet shifts by ``2 ln det C``), E and A in the caller's units.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from core.blas import blas_single_threaded
from core.candidates import expand_kinds
from core.identifiability import identify
from core.jacobian import error_propagation
from core.measurements import Noise, rows_per_pose
from core.observability import Indices, d_efficiency, observability_indices
from core.relaxation import (
    CONIC_MAX_N,
    FIRST_ORDER_TIME_S,
    RelaxationError,
    RelaxationResult,
    a_bound,
    e_bound,
    relaxation,
    round_largest,
)
from core.robot import RobotModel

CRITERIA = ("D", "E", "A")
METHODS = ("auto", "greedy", "exchange", "relaxation")
#: Closed set of result statuses.
STATUSES = ("converged", "time_limit", "iteration_limit")
#: Regularization δ of X (work coordinates, where an average M-design has X ≈ I).
REGULARIZATION = 1e-7
#: Default number of perturbation restarts of ``auto``.
DEFAULT_RESTARTS = 48
#: Default restarts for the E and A criteria (their exchange is slower).
DEFAULT_RESTARTS_EA = 6
#: Candidates beyond the selection and the relaxation's support in the restarts' pool (+ 4M).
POOL_EXTRA = 200
#: Largest N for which ``auto`` also runs the conic (cvxpy + Clarabel) certificate.
AUTO_CONIC_MAX_N = 60
#: Largest N for which the E and A relaxations are solved (conic only).
CRITERION_CONIC_MAX_N = 300
#: Cap on exchange iterations (accepted swaps) per exchange run.
MAX_SWAPS = 10_000
_CHUNK_ELEMENTS = 400_000  # pair-matrix elements evaluated per chunk
#: Best adders evaluated first in each D exchange iteration.
SHORTLIST = 96


class SelectionError(ValueError):
    """A caller mistake in a selection request; the message names the field."""


@dataclass(frozen=True)
class Bound:
    """Certified bound from the convex relaxation (:mod:`core.relaxation`).

    Attributes
    ----------
    logdet_upper : B ≥ ln det(E_SᵀE_S) of every selection S of ``count`` candidates (same units
        as ``SelectionResult.logdet``).
    d_efficiency : ``exp((logdet − B)/L)`` of the returned selection, ≤ its true D-efficiency.
    method : ``"conic"`` (cvxpy + Clarabel) or ``"frank_wolfe"`` (first-order, Frank–Wolfe-type
        duality bound).
    relaxed_logdet : the relaxation's objective at its final point z.
    gap : ``logdet_upper − relaxed_logdet`` (how far the relaxation itself was from converged).
    status : the relaxation's status (``"converged"``, ``"inaccurate"``, ``"time_limit"``,
        ``"iteration_limit"``).
    iterations : relaxation iterations.
    elapsed_s : relaxation seconds.
    criterion_bound : for E, an upper bound on λ_min(X_S); for A, a lower bound on tr(X_S⁻¹);
        None for D or when not computed.
    criterion_efficiency : selection value over the bound (E) or bound over value (A), in [0, 1].
    """

    logdet_upper: float
    d_efficiency: float
    method: str
    relaxed_logdet: float
    gap: float
    status: str
    iterations: int
    elapsed_s: float
    criterion_bound: float | None = None
    criterion_efficiency: float | None = None


@dataclass(frozen=True)
class SelectionResult:
    """A selection of poses and how it was reached.

    Attributes
    ----------
    selected : int array (count,), indices into the candidates: the required ones first (in
        the order given), then the others.
    parameters : identified parameter names (the columns of E used), in column order.
    unidentifiable : parameters that the candidates cannot identify (left out).
    criterion : ``"D"``, ``"E"`` or ``"A"``.
    method : the method run (``"auto"``, ``"greedy"``, ``"exchange"``, ``"relaxation"``).
    logdet : ln det(E_SᵀE_S) of the selection (−inf if singular).
    indices : O1–O5 and logdet of the selection (whitened E if ``noise`` was given).
    bound : the relaxation's certified bound, or None when not computed.
    status : one of :data:`STATUSES`.
    time_limited : True when the time limit stopped a phase early (the best so far is returned).
    iterations : accepted exchange swaps over all exchange runs.
    elapsed_s : wall-clock seconds.
    warnings : human-readable notes.
    greedy_logdet : logdet after the greedy phase.
    restarts : perturbation restarts run (auto).
    criterion_value : the criterion of the selection in the caller's units: logdet (D),
        λ_min(E_SᵀE_S) (E) or tr((E_SᵀE_S)⁻¹) (A, smaller is better).
    """

    selected: np.ndarray
    parameters: tuple[str, ...]
    unidentifiable: tuple[str, ...]
    criterion: str
    method: str
    logdet: float
    indices: Indices
    bound: Bound | None
    status: str
    time_limited: bool
    iterations: int
    elapsed_s: float
    warnings: tuple[str, ...]
    greedy_logdet: float = -math.inf
    restarts: int = 0
    criterion_value: float = math.nan


# ============================================================== small batched linear algebra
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


# ============================================================== criteria on work blocks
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

    def first_order(self, X: np.ndarray) -> tuple[np.ndarray, object]:
        """Per-candidate t_i with ``gain(i in, j out) ≤ t_i − t_j``, and a cache for pairs."""
        raise NotImplementedError

    def pair_gains(
        self, X: np.ndarray, cache: object, cand: np.ndarray, out: np.ndarray
    ) -> np.ndarray:
        raise NotImplementedError

    def tolerance(self, value: float) -> float:
        return 1e-9 * max(1.0, abs(value))


class _DCriterion(_Criterion):
    name = "D"

    def value(self, X: np.ndarray) -> float:
        return logdet_spd(X)

    def add_gains(self, X: np.ndarray, idx: np.ndarray) -> np.ndarray:
        Ui = self.U[idx]
        P = quad_diag(Ui @ inv_spd(X), Ui)
        return logdet_batch(self.eye_r + P)

    def first_order(self, X: np.ndarray) -> tuple[np.ndarray, object]:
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

    def first_order(self, X: np.ndarray) -> tuple[np.ndarray, object]:
        Xinv = inv_spd(X)
        W = self.U @ Xinv
        H = np.matmul(W, W.transpose(0, 2, 1))
        P = quad_diag(W, self.U)
        return np.trace(H, axis1=1, axis2=2), (W, P, H)

    def pair_gains(
        self, X: np.ndarray, cache: object, cand: np.ndarray, out: np.ndarray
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
        return 1e-10 * max(1e-300, abs(value))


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

    def first_order(self, X: np.ndarray) -> tuple[np.ndarray, object]:
        _, vecs = np.linalg.eigh(X)
        v = vecs[:, 0]
        return np.sum((self.U @ v) ** 2, axis=1), None

    def pair_gains(
        self, X: np.ndarray, cache: object, cand: np.ndarray, out: np.ndarray
    ) -> np.ndarray:
        lam0 = self.value(X)
        Ai = np.matmul(self.U[cand].transpose(0, 2, 1), self.U[cand])
        Aj = np.matmul(self.U[out].transpose(0, 2, 1), self.U[out])
        Y = X[None, None] + Ai[:, None] - Aj[None]
        return np.linalg.eigvalsh(Y)[..., 0] - lam0

    def tolerance(self, value: float) -> float:
        return 1e-10 * max(1e-300, abs(value))


_CRITERION_CLASSES = {"D": _DCriterion, "E": _ECriterion, "A": _ACriterion}


# ============================================================== greedy and exchange
class _Clock:
    def __init__(self, time_limit_s: float | None) -> None:
        self.start = time.perf_counter()
        self.deadline = math.inf if time_limit_s is None else self.start + time_limit_s
        self.hit = False

    def over(self) -> bool:
        if time.perf_counter() >= self.deadline:
            self.hit = True
        return self.hit

    def remaining(self) -> float:
        return self.deadline - time.perf_counter()

    def elapsed(self) -> float:
        return time.perf_counter() - self.start


def greedy(
    crit: _Criterion,
    count: int,
    start: np.ndarray,
    clock: _Clock,
    banned: np.ndarray | None = None,
) -> np.ndarray:
    """Forward selection from ``start`` up to ``count`` poses; returns indices in pick order.

    D and A evaluate every candidate's exact gain by a rank-r update; E evaluates λ_min exactly
    on a shortlist ranked by the first-order bound (the regularized D gain while singular).
    On the time limit the remaining picks are the best by the current gains, all at once.
    """
    U = crit.U
    N = U.shape[0]
    selected = [int(i) for i in start]
    taken = np.zeros(N, dtype=bool)
    taken[selected] = True
    if banned is not None:
        taken_or_banned = taken | banned
    else:
        taken_or_banned = taken.copy()
    if int((~taken_or_banned).sum()) < count - len(selected):
        taken_or_banned = taken.copy()  # not enough candidates without the banned ones
    if crit.name == "D":
        return _greedy_d(
            U, crit.component_major(), count, selected, ~taken_or_banned, clock, crit.delta
        )
    X = crit.base(np.array(selected, dtype=int))
    d_crit = _DCriterion(U, crit.delta)
    while len(selected) < count:
        avail = np.flatnonzero(~taken_or_banned)
        if clock.over():
            need = count - len(selected)
            gains = d_crit.add_gains(X, avail)
            pick = avail[np.argsort(-gains, kind="stable")[:need]]
            selected.extend(int(i) for i in pick)
            break
        if crit.name == "A":
            gains = crit.add_gains(X, avail)
            best = int(avail[np.argmax(gains)])
        elif crit.value(X) <= 10 * crit.delta:  # E while singular: build the rank (D gains)
            gains = d_crit.add_gains(X, avail)
            best = int(avail[np.argmax(gains)])
        else:  # E: exact λ_min on a shortlist ranked by the first-order increase vᵀA_iv
            t, _ = crit.first_order(X)
            ta = t[avail]
            k = min(_ECriterion.shortlist, avail.size)
            short = avail[np.argpartition(-ta, k - 1)[:k]] if k < avail.size else avail
            gains = crit.add_gains(X, short)
            best = int(short[np.argmax(gains)])
        selected.append(best)
        taken_or_banned[best] = True
        X = X + U[best].T @ U[best]
    return np.array(selected, dtype=int)


@dataclass
class _ExchangeOutcome:
    selected: np.ndarray
    value: float
    swaps: int
    status: str


def exchange(
    crit: _Criterion,
    selected: np.ndarray,
    n_fixed: int,
    clock: _Clock,
    max_swaps: int = MAX_SWAPS,
) -> _ExchangeOutcome:
    """Fedorov exchange: apply an improving swap until none improves.

    ``selected[:n_fixed]`` are required and never swapped out. Candidates are taken in
    descending first-order score t (32 first, then in chunks); each chunk's pairs with every
    free selected pose are evaluated exactly and the best swap of the first chunk that improves
    is applied. The bound ``gain(i, j) ≤ t_i − t_j`` ends the search when no remaining
    candidate can improve (E: at most :attr:`_ECriterion.exchange_shortlist` candidates).
    """
    if crit.name == "D":
        return _exchange_d(
            crit.U, crit.component_major(), selected, n_fixed, clock, crit.delta, max_swaps
        )
    U = crit.U
    N, r, _ = U.shape
    sel = np.array(selected, dtype=int)
    X = crit.base(sel)
    value = crit.value(X)
    swaps = 0
    status = "converged"
    free_pos = np.arange(n_fixed, sel.size)
    if free_pos.size == 0 or sel.size >= N:
        return _ExchangeOutcome(sel, value, 0, status)
    while True:
        if clock.over():
            status = "time_limit"
            break
        if swaps >= max_swaps:
            status = "iteration_limit"
            break
        t, cache = crit.first_order(X)
        out = sel[free_pos]
        t_out_min = float(t[out].min())
        mask = np.ones(N, dtype=bool)
        mask[sel] = False
        cand = np.flatnonzero(mask)
        cand = cand[np.argsort(-t[cand], kind="stable")]
        tol = crit.tolerance(value)
        best_pair = None
        per_pair = crit.L**2 if crit.name == "E" else (2 * r) ** 2
        chunk = max(1, _CHUNK_ELEMENTS // (out.size * per_pair))
        edges = [0, min(32, cand.size, chunk)]
        while edges[-1] < cand.size:
            edges.append(min(edges[-1] + chunk, cand.size))
        evaluated = 0
        for lo, hi in zip(edges[:-1], edges[1:], strict=True):
            block = cand[lo:hi]
            if t[block[0]] - t_out_min <= tol:  # no remaining pair can improve
                break
            if crit.name == "E" and evaluated >= _ECriterion.exchange_shortlist:
                break
            g = crit.pair_gains(X, cache, block, out)
            evaluated += block.size
            k = int(np.argmax(g))
            if g.flat[k] > tol:  # the best swap of the first chunk that improves
                best_pair = (int(block[k // out.size]), int(k % out.size))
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
        X = X + U[i_in].T @ U[i_in] - U[j_out].T @ U[j_out]
        X = (X + X.T) * 0.5
        if swaps % 25 == 24:  # refresh against drift of the running sum
            X = crit.base(sel)
        value = crit.value(X)
        swaps += 1
    return _ExchangeOutcome(sel, crit.value(crit.base(sel)), swaps, status)


# ============================================================== D: incremental fast paths
# The D kernels keep every per-candidate quantity component-major: U as (L, r, N), P as
# (r, r, N). A per-entry operation over all candidates is then one long contiguous vector
# operation (numpy is slow on the stacked tiny r × r matrices of the (N, r, r) layout).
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
    clock: _Clock,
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
    clock: _Clock,
    delta: float,
    max_swaps: int,
) -> _ExchangeOutcome:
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
    status = "converged"
    free_pos = np.arange(n_fixed, sel.size)
    if free_pos.size == 0 or sel.size >= N:
        return _ExchangeOutcome(sel, state.value(), 0, status)
    in_sel = np.zeros(N, dtype=bool)
    chunk = max(SHORTLIST, _CHUNK_ELEMENTS // (free_pos.size * r * r))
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
        tol = 1e-9 * max(1.0, abs(state.value()))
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
    return _ExchangeOutcome(sel, logdet_spd(delta * np.eye(L) + gram(U, sel)), swaps, status)


# ============================================================== problem set-up
@dataclass(frozen=True)
class _Problem:
    E_rows: np.ndarray  # (m, L) identified columns (whitened by noise)
    row_pose: np.ndarray
    U: np.ndarray  # (N, r, L) blocks in the caller's units
    parameters: tuple[str, ...]
    unidentifiable: tuple[str, ...]
    kinds: np.ndarray


def _check_count(count: object, n: int, n_required: int) -> int:
    if isinstance(count, bool) or not isinstance(count, int | np.integer):
        raise SelectionError(f"count: expected a positive integer, got {count!r}")
    count = int(count)
    if count < 1:
        raise SelectionError(f"count: expected a positive integer, got {count}")
    if count > n:
        raise SelectionError(f"count: {count} poses requested but only {n} candidates given")
    if count < n_required:
        raise SelectionError(
            f"count: {count} is smaller than the {n_required} required poses; raise count "
            "or remove some from required"
        )
    return count


def _check_required(required: Sequence[int], n: int) -> np.ndarray:
    try:
        req = np.asarray(list(required))
    except TypeError:
        raise SelectionError("required: expected a list of candidate indices") from None
    if req.size == 0:
        return np.zeros(0, dtype=int)
    if req.ndim != 1 or not (
        np.issubdtype(req.dtype, np.integer)
        or (np.issubdtype(req.dtype, np.floating) and np.all(req == np.round(req)))
    ):
        raise SelectionError("required: expected a list of integer candidate indices")
    req = req.astype(int)
    bad = np.flatnonzero((req < 0) | (req >= n))
    if bad.size:
        raise SelectionError(
            f"required[{bad[0]}]: index {req[bad[0]]} is not a candidate (0..{n - 1})"
        )
    uniq, first = np.unique(req, return_index=True)
    if uniq.size != req.size:
        dup = sorted(set(range(req.size)) - set(first.tolist()))[0]
        raise SelectionError(f"required[{dup}]: candidate {req[dup]} is listed twice")
    return req


def _problem(
    model: RobotModel,
    q_deg: np.ndarray,
    kinds: str | Sequence[str],
    parameters: Sequence[str] | None,
    noise: Noise | None,
) -> _Problem:
    q = model.check_q(q_deg, where="candidates")
    n = q.shape[0]
    kinds_arr = expand_kinds(kinds, n) if isinstance(kinds, str) else None
    if kinds_arr is None:
        kinds_list = list(kinds)
        if len(kinds_list) != n:
            raise SelectionError(
                f"kinds: expected one measurement kind per candidate ({n}), got {len(kinds_list)}"
            )
        kinds_arr = expand_kinds(kinds_list, n, where="kinds")
    names = (
        list(model.parameter_names())
        if parameters is None
        else model.check_parameter_names(parameters)
    )
    if not names:
        raise SelectionError("parameters: expected at least one parameter name")
    if len(set(names)) != len(names):
        raise SelectionError("parameters: a parameter is listed twice")
    ep = error_propagation(model, q, kinds_arr, names, noise)
    idf = identify(ep.E, names)
    if parameters is not None and idf.dependent:
        details = "; ".join(
            f"{d.name} (= combination of {', '.join(d.combination)})"
            if d.combination
            else f"{d.name} (no effect on these measurements)"
            for d in idf.dependent
        )
        raise SelectionError(
            f"parameters: not identifiable from the candidates: {details}; remove them from "
            "parameters or measure more rows per pose"
        )
    if idf.rank == 0:
        raise SelectionError("parameters: no parameter is identifiable from the candidates")
    cols = [names.index(p) for p in idf.identifiable]
    E = np.asarray(ep.E[:, cols], order="C")
    rows = rows_per_pose(kinds_arr)
    r = int(rows.max())
    starts = np.cumsum(rows) - rows
    offset = np.arange(E.shape[0]) - starts[ep.row_pose]
    U = np.zeros((n, r, len(cols)))
    U[ep.row_pose, offset] = E
    return _Problem(
        E_rows=E,
        row_pose=ep.row_pose,
        U=U,
        parameters=tuple(idf.identifiable),
        unidentifiable=tuple(idf.unidentifiable),
        kinds=kinds_arr,
    )


def _work_blocks(U: np.ndarray, count: int, criterion: str) -> tuple[np.ndarray, float]:
    """Blocks in work coordinates, and the logdet shift: logdet = logdet_work + shift.

    D: whitened, ``U_i C⁻ᵀ`` with ``CCᵀ = (M/N) Σ A_i``; E/A: one scalar scale (the criteria
    depend on units, a common scale does not change their ranking).
    """
    n, _, L = U.shape
    total = gram(U, np.arange(n)) * (count / n)
    if criterion == "D":
        C = np.linalg.cholesky((total + total.T) * 0.5)
        Cinv_t = scipy.linalg.solve_triangular(C, np.eye(L), lower=True).T
        return U @ Cinv_t, float(2.0 * np.sum(np.log(np.diag(C))))
    s = L / float(np.trace(total))
    return U * math.sqrt(s), -L * math.log(s)


# ============================================================== the public function
@blas_single_threaded
def select_poses(
    model: RobotModel,
    q_deg: np.ndarray,
    kinds: str | Sequence[str] = "position",
    count: int = 30,
    criterion: str = "D",
    method: str = "auto",
    required: Sequence[int] = (),
    parameters: Sequence[str] | None = None,
    noise: Noise | None = None,
    time_limit_s: float | None = None,
    seed: int | None = None,
    restarts: int | None = None,
) -> SelectionResult:
    """Choose ``count`` of the candidate poses that maximize the observability criterion.

    Parameters
    ----------
    model : the robot (nominal model; E is linearized at it).
    q_deg : array, shape (N, n), candidate joint readings in degrees.
    kinds : measurement kind per candidate: one kind for all, a cycle such as ``"xyz"``, or a
        sequence of N kinds (CONVENTIONS.md: pose 6 rows, position 3, x/y/z 1).
    count : M, poses to select (required ones included).
    criterion : ``"D"`` (max ln det EᵀE, = max O1), ``"E"`` (max σ_min) or ``"A"``
        (min tr (EᵀE)⁻¹).
    method : ``"auto"`` (greedy → exchange → relaxation bound → guided and perturbation
        restarts), ``"greedy"``, ``"exchange"`` (greedy then exchange), ``"relaxation"``
        (relaxation → round → exchange polish, with the bound).
    required : candidate indices that must be in the selection (e.g. already measured).
    parameters : names to identify (default: every geometric parameter the candidates identify).
    noise : row noise; when given, E is whitened and the indices are dimensionless.
    time_limit_s : wall-clock limit; on it the best selection so far is returned with status
        ``"time_limit"`` (set-up and the first M picks are always completed).
    seed : seed of the restarts' random perturbations (same seed, same result).
    restarts : perturbation restarts of ``auto`` (default :data:`DEFAULT_RESTARTS`).

    Returns
    -------
    SelectionResult

    Raises
    ------
    SelectionError
        count out of range, bad ``required``, ``parameters`` not identifiable from the candidates,
        or ``count`` too small to identify the parameters at all.
    core.robot.ModelError
        malformed joint readings or unknown parameter names.
    """
    clock = _Clock(_check_time_limit(time_limit_s))
    if criterion not in CRITERIA:
        raise SelectionError(f"criterion: expected one of {list(CRITERIA)}, got {criterion!r}")
    if method not in METHODS:
        raise SelectionError(f"method: expected one of {list(METHODS)}, got {method!r}")
    if restarts is None:
        restarts = DEFAULT_RESTARTS if criterion == "D" else DEFAULT_RESTARTS_EA
    elif isinstance(restarts, bool) or not isinstance(restarts, int) or restarts < 0:
        raise SelectionError(f"restarts: expected a non-negative integer, got {restarts!r}")
    prob = _problem(model, q_deg, kinds, parameters, noise)
    N, r, L = prob.U.shape
    req = _check_required(required, N)
    count = _check_count(count, N, req.size)
    rows = rows_per_pose(prob.kinds)
    free_rows = np.sort(np.delete(rows, req))[::-1][: count - req.size]
    max_rows = int(rows[req].sum() + free_rows.sum())
    if max_rows < L:
        raise SelectionError(
            f"count: {count} poses give at most {max_rows} measured rows, fewer than the {L} "
            "identifiable parameters; raise count, measure more per pose, or pass fewer "
            "parameters"
        )
    rng = np.random.default_rng(seed)
    Uw, shift = _work_blocks(prob.U, count, criterion)
    crit = _CRITERION_CLASSES[criterion](Uw, REGULARIZATION)
    warnings: list[str] = []
    bound: Bound | None = None
    swaps = 0
    n_restarts = 0
    status = "converged"

    def merge(st: str) -> None:
        nonlocal status
        if st != "converged" and status == "converged":
            status = st

    bound_w = None
    greedy_value = -math.inf
    if method == "relaxation":
        bound_w = _relax(crit, count, req, clock, None, N <= CONIC_MAX_N, warnings)
        if bound_w is not None:
            sel = round_largest(bound_w.z, count, req)
        else:  # the relaxation failed (warned): fall back to greedy
            sel = greedy(crit, count, req, clock)
        best = exchange(crit, sel, req.size, clock)
        swaps += best.swaps
        merge(best.status)
        sel = best.selected
    else:
        sel = greedy(crit, count, req, clock)
        greedy_value = crit.value(crit.base(sel))
        if method != "greedy":
            best = exchange(crit, sel, req.size, clock)
            swaps += best.swaps
            merge(best.status)
            sel = best.selected
        if method == "auto":
            if not clock.over():
                bound_w = _relax(crit, count, req, clock, sel, N <= AUTO_CONIC_MAX_N, warnings)
            if bound_w is not None and not clock.over():
                start = round_largest(bound_w.z, count, req)
                if set(start.tolist()) != set(sel.tolist()):
                    guided = exchange(crit, start, req.size, clock)
                    swaps += guided.swaps
                    if guided.value > crit.value(crit.base(sel)) + crit.tolerance(guided.value):
                        sel = guided.selected
            z = None if bound_w is None else bound_w.z
            pool = _restart_pool(crit, sel, z, count)
            sub = _CRITERION_CLASSES[criterion](crit.U[pool], crit.delta)
            where = np.full(N, -1)
            where[pool] = np.arange(pool.size)
            sel_sub, k, s = _perturbation_restarts(
                sub,
                where[sel],
                req.size,
                count,
                restarts,
                clock,
                rng,
                None if z is None else z[pool],
            )
            n_restarts += k
            swaps += s
            if pool.size < N and not clock.over():  # polish over all candidates
                final = exchange(crit, pool[sel_sub], req.size, clock)
                swaps += final.swaps
                sel = final.selected
            else:
                sel = pool[sel_sub]
    if clock.hit:
        status = "time_limit"
    req_set = set(req.tolist())
    sel = np.concatenate([req, np.array([i for i in sel if i not in req_set], dtype=int)])
    E_sel = prob.E_rows[np.isin(prob.row_pose, sel)]
    indices = observability_indices(E_sel, count)
    if bound_w is not None:
        bound = _to_bound(bound_w, shift, indices.logdet, L, criterion, crit, sel, prob)
    if not math.isfinite(indices.logdet):
        warnings.append(
            "the selected poses do not identify every parameter (EᵀE singular); the candidates "
            "may be too few or too alike for this count"
        )
    crit_value = _criterion_value(criterion, prob.U, sel, indices)
    return SelectionResult(
        selected=sel,
        parameters=prob.parameters,
        unidentifiable=prob.unidentifiable,
        criterion=criterion,
        method=method,
        logdet=indices.logdet,
        indices=indices,
        bound=bound,
        status=status,
        time_limited=clock.hit,
        iterations=swaps,
        elapsed_s=clock.elapsed(),
        warnings=tuple(warnings),
        greedy_logdet=(
            float(greedy_value + shift) if criterion == "D" and method != "relaxation" else math.nan
        ),
        restarts=n_restarts,
        criterion_value=crit_value,
    )


def _check_time_limit(time_limit_s: float | None) -> float | None:
    if time_limit_s is None:
        return None
    try:
        value = float(time_limit_s)
    except (TypeError, ValueError):
        raise SelectionError("time_limit_s: expected a positive number of seconds") from None
    if not math.isfinite(value) or value <= 0:
        raise SelectionError(f"time_limit_s: expected a positive number of seconds, got {value}")
    return value


def _criterion_value(criterion: str, U: np.ndarray, sel: np.ndarray, indices: Indices) -> float:
    if criterion == "D":
        return indices.logdet
    s = indices.singular_values
    if criterion == "E":
        return float(s[-1] ** 2)
    return float(np.sum(1.0 / s**2)) if s[-1] > 0 else math.inf


def _relax(
    crit: _Criterion,
    count: int,
    req: np.ndarray,
    clock: _Clock,
    sel: np.ndarray | None,
    conic: bool,
    warnings: list[str],
) -> RelaxationResult | None:
    """The relaxation bound in work coordinates (None, with a warning, if the solver failed).

    D: conic when ``conic`` else first-order from the uniform point (so the rounding is the same
    as ``method="relaxation"``'s). E/A: the D bound by the first-order method; the criterion's
    bound from the conic solve when N ≤ :data:`CRITERION_CONIC_MAX_N`, and always from the
    weights ``vvᵀ`` / ``X⁻²`` of X(z) and of the selection ``sel`` (valid for any weight, see
    :mod:`core.relaxation`), the best of them.
    """
    U = crit.U
    N = U.shape[0]
    remaining = clock.remaining()
    # with a time limit, leave half of what remains for the polish and restarts
    limit = min(0.5 * remaining, FIRST_ORDER_TIME_S) if math.isfinite(remaining) else None
    z0 = None
    try:
        if crit.name == "D" or not conic and N > CRITERION_CONIC_MAX_N:
            res = relaxation(
                U,
                count,
                req,
                "D",
                "conic" if conic and crit.name == "D" else "frank_wolfe",
                z0,
                limit,
            )
        else:
            res_c = relaxation(U, count, req, crit.name, "conic", None, limit)
            res_d = relaxation(U, count, req, "D", "frank_wolfe", z0, limit)
            res = RelaxationResult(
                z=res_c.z,
                logdet_upper=min(res_c.logdet_upper, res_d.logdet_upper),
                relaxed_logdet=res_d.relaxed_logdet,
                method=res_c.method,
                status=res_c.status,
                iterations=res_c.iterations + res_d.iterations,
                elapsed_s=res_c.elapsed_s + res_d.elapsed_s,
                warnings=res_c.warnings + res_d.warnings,
                criterion=crit.name,
                criterion_bound=res_c.criterion_bound,
            )
    except RelaxationError as exc:
        warnings.append(f"{exc} (no bound reported)")
        return None
    if crit.name != "D":
        # Bounds from any PSD weight are valid: also try X(z) of the relaxation and X_S of the
        # current selection, keep the best (E: smallest upper bound, A: largest lower bound).
        mats = [np.einsum("n,nri,nrj->ij", res.z, U, U)]
        if sel is not None:
            mats.append(gram(U, sel))
        if crit.name == "E":
            cands = [
                e_bound(U, np.outer(v[:, 0], v[:, 0]), count, req)
                for v in (np.linalg.eigh(X)[1] for X in mats)
            ]
            if res.criterion_bound is not None:
                cands.append(res.criterion_bound)
            value = min(cands)
        else:
            cands = [a_bound(U, X, count, req) for X in mats]
            if res.criterion_bound is not None:
                cands.append(res.criterion_bound)
            value = max(cands)
        res = dataclasses.replace(res, criterion=crit.name, criterion_bound=float(value))
    warnings.extend(res.warnings)
    if res.status == "time_limit":
        warnings.append("relaxation: stopped at the time limit; its bound is valid but looser")
    return res


def _restart_pool(
    crit: _Criterion, sel: np.ndarray, z: np.ndarray | None, count: int
) -> np.ndarray:
    """Candidates the restarts search over (sorted): the selection, the relaxation's support
    (z > 1e-6, at most k = :data:`POOL_EXTRA` + 4M of the largest z) and the k largest
    leverages ``tr(X_S⁻¹A_i)``.

    Restarts on this pool are cheap; the best result is polished over all candidates after.
    """
    N = crit.U.shape[0]
    keep = np.zeros(N, dtype=bool)
    keep[sel] = True
    k = min(N, POOL_EXTRA + 4 * count)
    if z is not None:  # the relaxation's support, at most k candidates (largest z first)
        top_z = np.argpartition(-z, k - 1)[:k] if k < N else np.arange(N)
        keep[top_z[z[top_z] > 1e-6]] = True
    t, _ = _DCriterion(crit.U, crit.delta).first_order(_DCriterion(crit.U, crit.delta).base(sel))
    keep[np.argpartition(-t, k - 1)[:k] if k < N else np.arange(N)] = True
    return np.flatnonzero(keep)


def _perturbation_restarts(
    crit: _Criterion,
    sel: np.ndarray,
    n_fixed: int,
    count: int,
    restarts: int,
    clock: _Clock,
    rng: np.random.Generator,
    z: np.ndarray | None = None,
) -> tuple[np.ndarray, int, int]:
    """Restarts from the best selection so far, each polished by exchange; keep improvements.

    Odd restarts (and all when no relaxed ``z`` is given) perturb the best: drop a random 20 %
    of its free poses (at least 2), refill greedily without them. Even restarts draw a fresh
    start by randomized rounding of the relaxation: the free poses with the largest
    ``ln z_i + Gumbel noise`` (a sample without replacement with probabilities ∝ z).
    """
    best = np.array(sel, dtype=int)
    best_value = crit.value(crit.base(best))
    N = crit.U.shape[0]
    n_free = count - n_fixed
    done = swaps = 0
    if n_free < 1 or N <= count:
        return best, 0, 0
    fixed = best[:n_fixed]
    free_mask = np.ones(N, dtype=bool)
    free_mask[fixed] = False
    free_idx = np.flatnonzero(free_mask)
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
            start = greedy(crit, count, np.delete(best, drop), clock, banned=banned)
        out = exchange(crit, start, n_fixed, clock)
        done += 1
        swaps += out.swaps
        if out.value > best_value + crit.tolerance(best_value):
            best, best_value = out.selected, out.value
    return best, done, swaps


def _to_bound(
    bw: object,
    shift: float,
    logdet: float,
    L: int,
    criterion: str,
    crit: _Criterion,
    sel: np.ndarray,
    prob: _Problem,
) -> Bound:
    """Work-coordinate relaxation result → :class:`Bound` in the caller's units."""
    upper = bw.logdet_upper + shift
    crit_bound = crit_eff = None
    if criterion != "D" and bw.criterion_bound is not None:
        # E/A work coordinates are the caller's times one scalar s = exp(−shift / L).
        s = math.exp(-shift / L)
        X = gram(prob.U, sel)
        if criterion == "E":
            crit_bound = bw.criterion_bound / s
            value = float(np.linalg.eigvalsh(X)[0])
            crit_eff = max(0.0, min(1.0, value / crit_bound)) if crit_bound > 0 else None
        else:
            crit_bound = bw.criterion_bound * s
            try:
                value = float(np.trace(inv_spd(X)))
                crit_eff = max(0.0, min(1.0, crit_bound / value))
            except np.linalg.LinAlgError:
                crit_eff = 0.0
    return Bound(
        logdet_upper=float(upper),
        d_efficiency=d_efficiency(logdet, upper, L),
        method=bw.method,
        relaxed_logdet=float(bw.relaxed_logdet + shift),
        gap=float(bw.logdet_upper - bw.relaxed_logdet),
        status=bw.status,
        iterations=int(bw.iterations),
        elapsed_s=float(bw.elapsed_s),
        criterion_bound=crit_bound,
        criterion_efficiency=crit_eff,
    )
