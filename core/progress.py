"""Progress of a long engine call, reported to an optional callback (like scipy's ``callback``).

The selection entry points (:func:`core.selection.select_blocks`, :func:`core.selection.
select_poses`) and the calibration (:func:`core.estimation.calibrate`) take
``progress: Callable[[Progress], None] | None``. A :class:`Reporter` calls it at most every
:data:`PROGRESS_PERIOD_S` seconds (checked once per outer iteration: a greedy pick, an exchange
swap, a relaxation checkpoint, a restart, a solver evaluation; never per pose), once at each
phase change, and once at the end. Without a callback a reporter only counts and compares one
float per iteration: the search, and so the result, is the same with or without it.
"""

from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Callable, Iterator
from contextvars import ContextVar
from dataclasses import dataclass

import numpy as np

from core.errors import InputError

#: Least seconds between two throttled reports (phase changes and the end are always sent).
PROGRESS_PERIOD_S = 0.2

#: Phases of a selection, in the order ``auto`` runs them (``done`` ends every call).
SELECTION_PHASES = ("greedy", "exchange", "bound", "guided", "restarts", "polish", "done")


@dataclass(frozen=True, kw_only=True)
class Progress:
    """A snapshot of a running engine call.

    Attributes
    ----------
    phase : what runs now: a selection phase (:data:`SELECTION_PHASES`), a calibration's
        ``"fit"``, ``"robust"`` or ``"assessment"``; ``"done"`` at the end.
    fraction : 0..1, share of the current phase's work done when it is known in advance
        (greedy: poses picked of ``count``; restarts: restarts run of their number); None when it
        is not (an exchange or a relaxation stops when nothing improves).
    iterations : accepted exchange swaps so far (selections; ``SelectionResult.iterations`` at
        the end); calibration: 0 while it runs, the result's iterations at ``"done"``.
    best : the criterion of the best complete selection so far, in the units and direction of
        ``SelectionResult.criterion_value``: D ln det(EᵀE) (larger is better), E λ_min(EᵀE)
        (larger), A tr((EᵀE)⁻¹) (smaller), I tr(W C) (smaller); None before the first
        complete selection (during the first greedy pass). It is the exact value of the
        search's incumbent, which the search ranks by its own (regularized, work-coordinate)
        criterion: for D and I that order is the exact one, so ``best`` only improves; for E
        and A the regularization can reorder close selections. At ``"done"`` it equals the
        result's value. Calibration: None.
    bound : the certified bound on ``best`` over every selection of ``count`` once known (D: an
        upper bound on ln det; E: upper on λ_min; A, I: lower bounds), else None.
    criterion : ``"D"``, ``"E"``, ``"A"`` or ``"I"`` (selections); None otherwise.
    evaluations : residual evaluations of every least-squares fit so far (calibration: the
        model selection's, the robust re-fit's and the assessment folds' included); None for
        selections.
    elapsed_s : seconds since the call started.
    """

    phase: str
    fraction: float | None = None
    iterations: int = 0
    best: float | None = None
    bound: float | None = None
    criterion: str | None = None
    evaluations: int | None = None
    elapsed_s: float = 0.0


ProgressCallback = Callable[[Progress], None]


def check_progress(progress: object) -> ProgressCallback | None:
    """``progress`` if it is None or callable, else ``InputError(field="progress")``."""
    if progress is not None and not callable(progress):
        raise InputError(
            f"expected a callable taking a Progress, or None; got {type(progress).__name__}",
            field="progress",
        )
    return progress


def _identity(value: float) -> float:
    return value


class Reporter:
    """Throttled reports of one call to ``callback`` (a no-op when it is None).

    Complete selections are offered with their *work* value, larger is better (the search's
    own, regularized criterion: D ln det, E λ_min, A −tr X⁻¹, I −tr(W X⁻¹), each in work
    coordinates): the best one is kept by that value, the order the search itself follows.
    :attr:`Progress.best` is :attr:`evaluate` of that selection (the exact criterion in the
    caller's units, as the result reports it; computed only when a report is sent), or
    :attr:`to_caller` of its work value when no evaluator is set. :attr:`index_map` maps the
    indices of a search on a subset of the candidates (the restarts' pool) back to all.
    """

    def __init__(
        self,
        callback: ProgressCallback | None,
        criterion: str | None = None,
        period_s: float | None = None,
    ) -> None:
        self.callback = callback
        self.criterion = criterion
        self.period_s = PROGRESS_PERIOD_S if period_s is None else period_s
        self.start = time.perf_counter()
        self._next = self.start if callback is not None else math.inf
        self.phase = "start"
        self.fraction: float | None = None
        self.iterations = 0
        self.evaluations: int | None = None
        self.best_work = -math.inf
        self.best_selection: np.ndarray | None = None
        self._best_value: float | None = None
        self.bound: float | None = None
        self.to_caller: Callable[[float], float] = _identity
        self.evaluate: Callable[[np.ndarray], float] | None = None
        self.index_map: np.ndarray | None = None
        self.reports = 0

    @property
    def active(self) -> bool:
        return self.callback is not None

    def due(self) -> bool:
        """True when a throttled report may be sent now (never without a callback)."""
        return self._next != math.inf and time.perf_counter() >= self._next

    def enter(self, phase: str, fraction: float | None = None) -> None:
        """A new phase starts: report it at once (when its name changes)."""
        changed = phase != self.phase
        self.phase, self.fraction = phase, fraction
        if changed and self.callback is not None:
            self.emit()

    def offer(self, value_work: float, selection: np.ndarray) -> None:
        """A complete ``selection`` of work value ``value_work`` was reached (keeps the best;
        nothing is kept without a callback)."""
        if self.callback is None:
            return
        if value_work > self.best_work:
            self.best_work = value_work
            sel = np.array(selection, dtype=int)
            self.best_selection = sel if self.index_map is None else self.index_map[sel]
            self._best_value = None
        if self.due():
            self.emit()

    def swapped(self) -> None:
        """One accepted exchange swap (counted even without a callback: cheap)."""
        self.iterations += 1

    def tick(self, fraction: float | None = None) -> None:
        """Progress within the phase; reported if due."""
        self.fraction = fraction
        if self.due():
            self.emit()

    def set_bound(self, bound: float) -> None:
        """A certified bound in the caller's units (each one valid; the tightest is kept by
        the caller's direction: upper bounds shrink, lower bounds grow)."""
        if not math.isfinite(bound):
            return
        self.bound = bound
        if self.due():
            self.emit()

    def best(self) -> float | None:
        """The criterion of the best selection so far in the caller's units (None if none)."""
        if self.best_selection is None:
            return None
        if self._best_value is None:
            if self.evaluate is not None:
                self._best_value = float(self.evaluate(self.best_selection))
            else:
                self._best_value = float(self.to_caller(self.best_work))
        value = self._best_value
        return value if math.isfinite(value) else None

    def emit(self, **final: object) -> None:
        """Send a report now (``final`` overrides fields, e.g. the exact end values)."""
        if self.callback is None:
            return
        now = time.perf_counter()
        fields: dict[str, object] = {
            "phase": self.phase,
            "fraction": self.fraction,
            "iterations": self.iterations,
            "best": self.best(),
            "bound": self.bound,
            "criterion": self.criterion,
            "evaluations": self.evaluations,
            "elapsed_s": now - self.start,
        }
        fields.update(final)
        self.callback(Progress(**fields))  # type: ignore[arg-type]
        self.reports += 1
        self._next = time.perf_counter() + self.period_s


#: The reporter of the calibration running in this context (:func:`reporting`); the fits deep
#: inside it (model selection, robust re-fit, assessment folds) count their evaluations on it
#: without a parameter threaded through every step.
_ACTIVE: ContextVar[Reporter | None] = ContextVar("core_progress_reporter", default=None)


@contextlib.contextmanager
def reporting(reporter: Reporter) -> Iterator[Reporter]:
    """Make ``reporter`` the :func:`active_reporter` inside the block (None without callback)."""
    token = _ACTIVE.set(reporter if reporter.active else None)
    try:
        yield reporter
    finally:
        _ACTIVE.reset(token)


def active_reporter() -> Reporter | None:
    """The reporter set by :func:`reporting` (None outside, or without a callback)."""
    return _ACTIVE.get()


def evaluated() -> None:
    """One residual evaluation of a calibration fit, counted on the active reporter."""
    reporter = _ACTIVE.get()
    if reporter is not None:
        reporter.evaluations = (reporter.evaluations or 0) + 1
        if reporter.due():
            reporter.emit()


def enter_phase(phase: str) -> None:
    """The active reporter's calibration enters ``phase`` (no-op without one)."""
    reporter = _ACTIVE.get()
    if reporter is not None:
        reporter.enter(phase)
