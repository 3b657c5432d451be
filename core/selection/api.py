"""Selection over arbitrary information blocks: :func:`select_blocks` and its result.

A candidate i with r_i measured rows contributes ``A_i = U_iᵀU_i`` with ``U_i`` its r_i × L rows
(zero-padded to r = max r_i); a selection S has ``X_S = Σ_{i∈S} A_i``. Criteria (larger is
better): ``D``: ``ln det X_S``; ``E``: ``λ_min(X_S)``; ``A``: ``−tr(X_S⁻¹)``. Methods:

* ``greedy``; ``exchange`` (greedy, then Fedorov exchange) — :mod:`core.selection.search`;
* ``relaxation``: the convex relaxation's certified bound, its largest z rounded and polished;
* ``auto``: greedy → exchange, the relaxation bound, a relaxation-guided start, and
  :data:`~core.selection.search.DEFAULT_RESTARTS` seeded restarts on a pool, then a final
  exchange over all candidates.

D works in whitened coordinates ``A_i → C⁻¹A_iC⁻ᵀ`` with ``CCᵀ = (M/N) Σ_all A_i`` (columns
equilibrated first; logdet shifts by ``2 ln det C``), E and A in the caller's units times one
scalar. The search is the same for the same input and seed: the clock only stops it at
``time_limit_s`` (then ``status="time_limit"``).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from core.errors import SelectionError
from core.observability import Indices, observability_indices
from core.progress import ProgressCallback, Reporter, check_progress
from core.relaxation import (
    RelaxationError,
    RelaxationResult,
    round_largest,
    whiten,
    whiten_with_factor,
)
from core.selection.bounds import Bound, relax_for_selection, to_bound
from core.selection.budget import Clock
from core.selection.criteria import CRITERION_CLASSES, REGULARIZATION, _Criterion
from core.selection.linalg import gram
from core.selection.search import (
    DEFAULT_RESTARTS,
    DEFAULT_RESTARTS_EA,
    exchange,
    greedy,
    perturbation_restarts,
    restart_pool,
)
from core.vocabulary import CRITERIA, METHODS, Criterion, Method, Outcome, Status

#: Default seed of the restarts' random draws: the same request gives the same answer.
DEFAULT_SEED = 0


@dataclass(frozen=True, kw_only=True)
class SelectionResult(Outcome):
    """A selection of candidates and how it was reached.

    Attributes
    ----------
    selected : int array (count,), indices into the candidates: the required ones first (in
        the order given), then the others.
    parameters : names of the columns of the blocks (identified parameters for poses).
    unidentifiable : parameters the candidates cannot identify (left out; poses only).
    criterion : ``"D"``, ``"E"`` or ``"A"``.
    method : the method run (``"auto"``, ``"greedy"``, ``"exchange"``, ``"relaxation"``).
    logdet : ln det(E_SᵀE_S) of the selection (−inf if singular).
    indices : O1–O5 and logdet of the selection (whitened E if ``noise`` was given).
    bound : the relaxation's certified bound, or None when not computed.
    greedy_logdet : logdet after the greedy phase (D; NaN otherwise).
    restarts : perturbation restarts run (auto).
    criterion_value : the criterion of the selection in the caller's units: logdet (D),
        λ_min(E_SᵀE_S) (E), tr((E_SᵀE_S)⁻¹) (A, smaller is better) or tr(W C) (I, smaller is
        better; C includes the prior).
    predicted_rms_mm, predicted_rms_lower_mm : I: ``sqrt(tr(W C))`` and the root of its
        certified lower bound over every selection of this count (NaN otherwise).
    count_lower : with ``target_rms_mm``: certified, no selection of fewer poses reaches it.
    status, message, iterations (accepted exchange swaps), elapsed_s, warnings :
        :class:`core.vocabulary.Outcome`; ``status`` is ``"converged"``, ``"time_limit"`` (the
        best selection so far) or ``"iteration_limit"`` (an exchange hit its swap cap).
    """

    selected: np.ndarray
    parameters: tuple[str, ...]
    unidentifiable: tuple[str, ...]
    criterion: Criterion
    method: Method
    logdet: float
    indices: Indices
    bound: Bound | None
    greedy_logdet: float = -math.inf
    restarts: int = 0
    criterion_value: float = math.nan
    predicted_rms_mm: float = math.nan
    predicted_rms_lower_mm: float = math.nan
    count_lower: int | None = None

    @property
    def time_limited(self) -> bool:
        """True when the time limit stopped a phase early (``status == "time_limit"``)."""
        return self.status == "time_limit"


def check_blocks(U: object) -> np.ndarray:
    """Blocks as float64 (N, r, L), finite, N, r, L ≥ 1 (``SelectionError(field="U")``)."""
    try:
        arr = np.asarray(U, dtype=float)
    except (TypeError, ValueError):
        raise SelectionError("expected numbers, shape (N, rows, L)", field="U") from None
    if arr.ndim != 3 or min(arr.shape) < 1:
        raise SelectionError(
            f"expected a non-empty array of shape (N, rows, L), got shape {arr.shape}", field="U"
        )
    if not np.all(np.isfinite(arr)):
        i = int(np.argwhere(~np.isfinite(arr))[0][0])
        raise SelectionError(f"candidate {i} has a NaN or infinite entry", field="U")
    return arr


def check_time_limit(time_limit_s: float | None) -> float | None:
    if time_limit_s is None:
        return None
    try:
        value = float(time_limit_s)
    except (TypeError, ValueError):
        raise SelectionError(
            "expected a positive number of seconds", field="time_limit_s"
        ) from None
    if not math.isfinite(value) or value <= 0:
        raise SelectionError(
            f"expected a positive number of seconds, got {value}", field="time_limit_s"
        )
    return value


def check_count(count: object, n: int, n_required: int) -> int:
    if isinstance(count, bool) or not isinstance(count, int | np.integer):
        raise SelectionError(f"expected a positive integer, got {count!r}", field="count")
    count = int(count)
    if count < 1:
        raise SelectionError(f"expected a positive integer, got {count}", field="count")
    if count > n:
        raise SelectionError(
            f"{count} poses requested but only {n} candidates given", field="count"
        )
    if count < n_required:
        raise SelectionError(
            f"{count} is smaller than the {n_required} required poses; raise count "
            "or remove some from required",
            field="count",
        )
    return count


def check_required(required: Sequence[int], n: int) -> np.ndarray:
    try:
        req = np.asarray(list(required))
    except TypeError:
        raise SelectionError("expected a list of candidate indices", field="required") from None
    if req.size == 0:
        return np.zeros(0, dtype=int)
    if req.ndim != 1 or not (
        np.issubdtype(req.dtype, np.integer)
        or (np.issubdtype(req.dtype, np.floating) and np.all(req == np.round(req)))
    ):
        raise SelectionError("expected a list of integer candidate indices", field="required")
    req = req.astype(int)
    bad = np.flatnonzero((req < 0) | (req >= n))
    if bad.size:
        raise SelectionError(
            f"index {req[bad[0]]} is not a candidate (0..{n - 1})", field=f"required[{bad[0]}]"
        )
    uniq, first = np.unique(req, return_index=True)
    if uniq.size != req.size:
        dup = sorted(set(range(req.size)) - set(first.tolist()))[0]
        raise SelectionError(f"candidate {req[dup]} is listed twice", field=f"required[{dup}]")
    return req


def work_blocks(U: np.ndarray, count: int, criterion: str) -> tuple[np.ndarray, float]:
    """Blocks in work coordinates, and the logdet shift: logdet = logdet_work + shift.

    D: whitened, ``U_i C⁻ᵀ`` with ``CCᵀ = (M/N) Σ A_i`` (columns equilibrated first only when
    that Cholesky factor does not exist in floating point, :func:`core.relaxation.whiten`);
    E/A: one scalar scale (the criteria depend on units, a common scale does not change their
    ranking). Raises ``SelectionError(field="U")`` when a column is zero or no Cholesky factor
    of the equilibrated ``Σ A_i`` exists (dependent columns; near-dependent ones are the
    caller's to remove, e.g. by :func:`core.identifiability.identify`).
    """
    n, _, L = U.shape
    try:
        try:
            Uw, shift, _ = whiten_with_factor(U, count)
        except RelaxationError:
            Uw, shift = whiten(U, count)
    except RelaxationError:
        raise SelectionError(
            "the candidates' columns are linearly dependent (Σ UᵢᵀUᵢ is singular); select "
            "on a base regressor (identifiable columns only)",
            field="U",
        ) from None
    if criterion == "D":
        return Uw, shift
    total = gram(U, np.arange(n)) * (count / n)
    s = L / float(np.trace(total))
    return U * math.sqrt(s), -L * math.log(s)


def _criterion_value(criterion: str, indices: Indices) -> float:
    if criterion == "D":
        return indices.logdet
    s = indices.singular_values
    if criterion == "E":
        return float(s[-1] ** 2)
    return float(np.sum(1.0 / s**2)) if s[-1] > 0 else math.inf


def _to_caller(criterion: str, shift: float, L: int) -> Callable[[float], float]:
    """Work-coordinate criterion value → ``criterion_value``'s units (see :func:`work_blocks`:
    D adds the logdet shift; E/A blocks are the caller's times √s, s = exp(−shift / L), and
    the work value of A is −tr(X_w⁻¹))."""
    if criterion == "D":
        return lambda v: v + shift
    s = math.exp(-shift / L)
    if criterion == "E":
        return lambda v: v / s
    return lambda v: -v * s


def _value_of(U: np.ndarray, criterion: str, count: int, sel: np.ndarray) -> float:
    """``criterion_value`` of a selection (as the result computes it)."""
    L = U.shape[2]
    return _criterion_value(criterion, observability_indices(U[sel].reshape(-1, L), count))


def _work_bound_to_caller(name: str, res: RelaxationResult, shift: float, L: int) -> float:
    """The relaxation's bound on the criterion in the caller's units (as :func:`to_bound`)."""
    if name == "D" or res.criterion_bound is None:
        return float(res.logdet_upper + shift) if name == "D" else math.nan
    s = math.exp(-shift / L)
    return float(res.criterion_bound / s if name == "E" else res.criterion_bound * s)


def _bound_value(criterion: str, bound: Bound | None) -> float | None:
    if bound is None:
        return None
    value = bound.logdet_upper if criterion == "D" else bound.criterion_bound
    return None if value is None or not math.isfinite(value) else float(value)


def select_blocks(
    U: np.ndarray,
    count: int | None,
    *,
    criterion: str = "D",
    method: str = "auto",
    required: Sequence[int] = (),
    time_limit_s: float | None = None,
    seed: int = DEFAULT_SEED,
    restarts: int | None = None,
    bound: bool | None = None,
    names: Sequence[str] | None = None,
    work: np.ndarray | None = None,
    prior: np.ndarray | None = None,
    target_rms_mm: float | None = None,
    progress: ProgressCallback | None = None,
) -> SelectionResult:
    """Choose ``count`` of N candidates, given as information blocks, maximizing the criterion.

    Parameters
    ----------
    U : array, shape (N, rows, L): candidate i's rows of the regressor (any units; zero rows pad
        candidates with fewer rows). ``Σ_i U_iᵀU_i`` must be nonsingular (a base regressor).
    count : M, candidates to select (required ones included).
    criterion : ``"D"`` (max ln det), ``"E"`` (max λ_min) or ``"A"`` (min tr X⁻¹).
    method : ``"auto"``, ``"greedy"``, ``"exchange"`` or ``"relaxation"`` (module docstring).
    required : candidate indices that must be in the selection.
    time_limit_s : wall-clock safety cap; on it the best selection so far is returned with
        ``status="time_limit"`` (set-up and the first M picks are always completed).
    seed : seed of the restarts' random draws (default :data:`DEFAULT_SEED`; same seed, same
        result).
    restarts : perturbation restarts of ``auto`` (default 48 for D, 6 for E/A).
    bound : compute the relaxation's certificate. Default (None): for ``auto`` and
        ``relaxation`` (where it also guides the search); ``greedy``/``exchange`` compute it only
        when True (it costs about as much as the search at N = 10,000), after the search, so
        the selection is the same either way.
    names : the L column names reported as ``parameters`` (default ``"u0"``, ``"u1"``, …).
    work : criterion ``"I"``: W (L × L) or work blocks J (P, k, L), ``W = (1/P) Σ J_pᵀJ_p``
        (:mod:`core.task_space`); the criterion is ``tr(W C)``, ``C = (X0 + Σ_S A_i)⁻¹``.
    prior : X0 (L × L), information of poses already measured (I or D: the next best poses).
    target_rms_mm : I: in place of ``count`` (None), the fewest poses with
        ``sqrt(tr(W C)) ≤ target_rms_mm`` and the certified floor ``count_lower``.
    progress : called with a :class:`core.progress.Progress` at each phase change, at most
        every :data:`core.progress.PROGRESS_PERIOD_S` s within a phase, and at the end (phase
        ``"done"``, ``best`` = ``criterion_value``, ``bound`` = the certified bound on it);
        ``best`` is the criterion of the best complete selection so far in the units of
        ``criterion_value``. It only observes: the result is the same without it.
    I and D with a prior run on :mod:`core.selection.task_space` (the bound is always
    computed there: it guides the search).

    Returns
    -------
    SelectionResult (``bound.logdet_upper`` ≥ ln det X_S of every selection of ``count``).

    Raises
    ------
    SelectionError
        malformed U, count out of range, bad ``required``, too few rows for L columns, dependent
        columns, unknown criterion/method, bad time limit or restarts (``field=`` names it).
    """
    reporter = Reporter(check_progress(progress), criterion if criterion in CRITERIA else None)
    clock = Clock(check_time_limit(time_limit_s), reporter)
    U = check_blocks(U)
    if criterion not in CRITERIA:
        raise SelectionError(
            f"expected one of {list(CRITERIA)}, got {criterion!r}", field="criterion"
        )
    if method not in METHODS:
        raise SelectionError(f"expected one of {list(METHODS)}, got {method!r}", field="method")
    if restarts is None:
        restarts = DEFAULT_RESTARTS if criterion == "D" else DEFAULT_RESTARTS_EA
    elif isinstance(restarts, bool) or not isinstance(restarts, int) or restarts < 0:
        raise SelectionError(f"expected a non-negative integer, got {restarts!r}", field="restarts")
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise SelectionError(f"expected a non-negative integer, got {seed!r}", field="seed")
    N, _, L = U.shape
    if names is None:
        names = tuple(f"u{k}" for k in range(L))
    elif len(names) != L:
        raise SelectionError(f"expected {L} column names, got {len(names)}", field="names")
    if criterion == "I" or prior is not None or target_rms_mm is not None:
        from core.selection.task_space import select_task_space  # it imports this module

        return select_task_space(
            U,
            count,
            criterion=criterion,
            work=work,
            prior=prior,
            target_rms_mm=target_rms_mm,
            method=method,
            required=required,
            time_limit_s=time_limit_s,
            seed=int(seed),
            restarts=restarts,
            names=names,
            progress=progress,
        )
    req = check_required(required, N)
    count = check_count(count, N, req.size)
    rows = np.count_nonzero(np.any(U != 0.0, axis=2), axis=1)  # measured rows per candidate
    free_rows = np.sort(np.delete(rows, req))[::-1][: count - req.size]
    max_rows = int(rows[req].sum() + free_rows.sum())
    if max_rows < L:
        raise SelectionError(
            f"{count} poses give at most {max_rows} measured rows, fewer than the {L} "
            "identifiable parameters; raise count, measure more per pose, or pass fewer "
            "parameters",
            field="count",
        )
    want_bound = method in ("auto", "relaxation") if bound is None else bool(bound)
    rng = np.random.default_rng(int(seed))
    Uw, shift = work_blocks(U, count, criterion)
    reporter.to_caller = _to_caller(criterion, shift, L)
    if reporter.active:
        reporter.evaluate = functools.partial(_value_of, U, criterion, count)
    crit = CRITERION_CLASSES[criterion](Uw, REGULARIZATION)
    warnings: list[str] = []
    search = _Search(crit, count, req, clock)
    bound_w: RelaxationResult | None = None
    greedy_value = -math.inf
    if method == "relaxation":
        bound_w = search.bound(None, shift, warnings)
        start = round_largest(bound_w.z, count, req) if bound_w is not None else None
        sel = search.exchange(start if start is not None else search.greedy())
    else:
        sel = search.greedy()
        greedy_value = crit.value(crit.base(sel))
        if method != "greedy":
            sel = search.exchange(sel)
        if method == "auto":
            if not clock.over():
                bound_w = search.bound(sel, shift, warnings)
            sel = search.auto(sel, bound_w, restarts, rng)
        elif want_bound and not clock.over():
            bound_w = search.bound(sel, shift, warnings)
    req_set = set(req.tolist())
    sel = np.concatenate([req, np.array([i for i in sel if i not in req_set], dtype=int)])
    indices = observability_indices(U[sel].reshape(-1, L), count)
    result_bound = None
    if bound_w is not None and want_bound:
        result_bound = to_bound(bound_w, shift, indices.logdet, L, criterion, U, sel)
    if not math.isfinite(indices.logdet):
        warnings.append(
            "the selected poses do not identify every parameter (EᵀE singular); the candidates "
            "may be too few or too alike for this count"
        )
    status: Status = "time_limit" if clock.hit else search.status
    value = _criterion_value(criterion, indices)
    reporter.phase, reporter.fraction = "done", 1.0
    reporter.emit(
        best=value if math.isfinite(value) else None,
        bound=_bound_value(criterion, result_bound),
        iterations=search.swaps,
    )
    return SelectionResult(
        selected=sel,
        parameters=tuple(names),
        unidentifiable=(),
        criterion=criterion,  # type: ignore[arg-type]
        method=method,  # type: ignore[arg-type]
        logdet=indices.logdet,
        indices=indices,
        bound=result_bound,
        greedy_logdet=(
            float(greedy_value + shift) if criterion == "D" and method != "relaxation" else math.nan
        ),
        restarts=search.restarts,
        criterion_value=value,
        status=status,
        message=_MESSAGES[status].format(count=count, n=N, swaps=search.swaps),
        iterations=search.swaps,
        elapsed_s=clock.elapsed(),
        warnings=tuple(warnings),
    )


_MESSAGES: dict[str, str] = {
    "converged": "selected {count} of {n} candidates; no exchange improves it ({swaps} swaps)",
    "time_limit": (
        "stopped at time_limit_s: the best selection found so far ({swaps} swaps); a longer "
        "time limit may find a better one"
    ),
    "iteration_limit": "an exchange run stopped at its swap cap ({swaps} swaps)",
}


class _Search:
    """The phases of one selection on a criterion, counting swaps and restarts."""

    def __init__(self, crit: _Criterion, count: int, req: np.ndarray, clock: Clock) -> None:
        self.crit, self.count, self.req, self.clock = crit, count, req, clock
        self.swaps = self.restarts = 0
        self.status: Status = "converged"

    def greedy(self) -> np.ndarray:
        self.clock.progress.enter("greedy", 0.0)
        return greedy(self.crit, self.count, self.req, self.clock)

    def bound(
        self, sel: np.ndarray | None, shift: float, warnings: list[str]
    ) -> RelaxationResult | None:
        """The relaxation bound in work coordinates; reported in the caller's units."""
        reporter = self.clock.progress
        reporter.enter("bound")
        on_bound = None
        if reporter.active and self.crit.name == "D":

            def on_bound(bound_w: float) -> None:
                reporter.set_bound(bound_w + shift)

        res = relax_for_selection(
            self.crit, self.count, self.req, self.clock, sel, warnings, on_bound
        )
        if res is not None:
            L = self.crit.L
            reporter.set_bound(_work_bound_to_caller(self.crit.name, res, shift, L))
        return res

    def exchange(self, sel: np.ndarray, phase: str = "exchange") -> np.ndarray:
        self.clock.progress.enter(phase)
        out = exchange(self.crit, sel, self.req.size, self.clock)
        self.swaps += out.swaps
        if out.status != "converged" and self.status == "converged":
            self.status = out.status
        return out.selected

    def auto(
        self,
        sel: np.ndarray,
        bound_w: RelaxationResult | None,
        restarts: int,
        rng: np.random.Generator,
    ) -> np.ndarray:
        """Relaxation-guided start, restarts on a pool, a final exchange over all candidates."""
        crit, count, req, clock = self.crit, self.count, self.req, self.clock
        N = crit.U.shape[0]
        if bound_w is not None and not clock.over():
            start = round_largest(bound_w.z, count, req)
            if set(start.tolist()) != set(sel.tolist()):
                clock.progress.enter("guided")
                guided = exchange(crit, start, req.size, clock)
                self.swaps += guided.swaps
                if guided.value > crit.value(crit.base(sel)) + crit.tolerance(guided.value):
                    sel = guided.selected
        z = None if bound_w is None else bound_w.z
        pool = restart_pool(crit, sel, z, count)
        sub = CRITERION_CLASSES[crit.name](crit.U[pool], crit.delta)
        where = np.full(N, -1)
        where[pool] = np.arange(pool.size)
        clock.progress.enter("restarts", 0.0)
        clock.progress.index_map = pool  # the restarts search the pool: report in all candidates
        sel_sub, k, s = perturbation_restarts(
            sub, where[sel], req.size, count, restarts, clock, rng, None if z is None else z[pool]
        )
        clock.progress.index_map = None
        self.restarts += k
        self.swaps += s
        if pool.size < N and not clock.over():  # polish over all candidates
            clock.progress.enter("polish")
            final = exchange(crit, pool[sel_sub], req.size, clock)
            self.swaps += final.swaps
            return final.selected
        return pool[sel_sub]
