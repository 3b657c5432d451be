"""What a relaxation solve returns, and how it fails (shared by the first-order and conic)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from core.vocabulary import Criterion, Outcome

#: Largest N for which the conic solver (cvxpy + Clarabel) is used, by ``relaxation(method=
#: "auto")`` and by :mod:`core.selection` alike; above it the first-order method (D) and the
#: weight-based E/A bounds are used. Clarabel's cost grows with N·L²: ~2 s at N = 100, L = 27.
CONIC_MAX_N = 60

#: Relaxation solvers: ``"conic"`` (cvxpy + Clarabel, any criterion) and ``"first_order"``
#: (spectral projected gradient on the D relaxation, certified by bound (1)).
RELAXATION_METHODS = ("conic", "first_order")


class RelaxationError(RuntimeError):
    """A relaxation solver failed (no usable point); the message carries a hint.

    Not an input error: the caller's request was valid, the numerics were not.
    """


@dataclass(frozen=True, kw_only=True)
class RelaxationResult(Outcome):
    """Result of a relaxation solve, in the coordinates of the blocks given.

    Attributes
    ----------
    z : array (N,), the final relaxed weights (feasible up to rounding).
    logdet_upper : certified bound (1) on ln det X_S of every selection S of ``count``.
    relaxed_logdet : ln det X(z).
    method : the solver that produced the bound: ``"conic"`` or ``"first_order"``.
    criterion : ``"D"``, ``"E"`` or ``"A"``.
    criterion_bound : E: upper bound on λ_min(X_S); A: lower bound on tr(X_S⁻¹); D: None.
    accurate : False when a conic solve ended at reduced accuracy or at a limit (the bound is
        valid but may be loose; :func:`core.relaxation.relaxation` then falls back to the
        first-order method).
    status, message, iterations, elapsed_s, warnings : :class:`core.vocabulary.Outcome`
        (``converged``, ``time_limit`` or ``iteration_limit``; a reduced-accuracy conic solve
        is a warning).
    """

    z: np.ndarray
    logdet_upper: float
    relaxed_logdet: float
    method: str
    criterion: Criterion = "D"
    criterion_bound: float | None = None
    accurate: bool = True
