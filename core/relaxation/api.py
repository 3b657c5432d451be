"""One entry point to the relaxation: solver choice (one N threshold), scaling, fallback."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np

from core.errors import SelectionError
from core.relaxation.conic import relax_conic
from core.relaxation.first_order import relax_d_first_order
from core.relaxation.result import CONIC_MAX_N, RELAXATION_METHODS, RelaxationResult
from core.relaxation.scaling import whiten
from core.vocabulary import CRITERIA

#: Warning added when the first-order method replaced a conic solve that was not optimal.
FALLBACK_WARNING = (
    "relaxation: the conic solve was not optimal; the bound is the better of it and the "
    "first-order method's"
)


def relaxation(
    U: np.ndarray,
    count: int,
    required: np.ndarray,
    criterion: str = "D",
    method: str = "auto",
    z0: np.ndarray | None = None,
    time_limit_s: float | None = None,
    *,
    whitened: bool = False,
    on_bound: Callable[[float], None] | None = None,
) -> RelaxationResult:
    """The relaxation with the bound in U's own coordinates.

    ``method``: ``"conic"``, ``"first_order"``, or ``"auto"`` (conic when N ≤
    :data:`CONIC_MAX_N`, else first-order; the E and A criterion bounds need the conic solve).
    D blocks are whitened internally (equilibrated, then ``(M/N) Σ A_i = I``) unless
    ``whitened`` says they already are. A D conic solve that is not optimal (reduced accuracy,
    a limit) falls back to the first-order method warm-started at its point; the smaller of
    the two certified bounds is reported, with :data:`FALLBACK_WARNING`. ``on_bound``
    receives the first-order method's certified D bound so far (U's coordinates) at each of
    its checkpoints (progress reports).

    Raises
    ------
    SelectionError : unknown ``criterion`` or ``method`` (``field=`` set).
    RelaxationError : the solver failed, or Σ A_i is singular.
    """
    N = U.shape[0]
    if criterion not in CRITERIA:
        raise SelectionError(
            f"expected one of {list(CRITERIA)}, got {criterion!r}", field="criterion"
        )
    if method == "auto":
        method = "conic" if N <= CONIC_MAX_N or criterion != "D" else "first_order"
    if method not in RELAXATION_METHODS:
        raise SelectionError(
            f"expected 'auto' or one of {list(RELAXATION_METHODS)}, got {method!r}",
            field="method",
        )
    required = np.asarray(required, dtype=int)
    if criterion != "D" and method == "conic":
        return relax_conic(U, count, required, criterion, time_limit_s)
    Uw, shift = (U, 0.0) if whitened else whiten(U, count)
    report = None
    if on_bound is not None:

        def report(bound: float) -> None:
            on_bound(bound + shift)

    if method == "first_order":
        res = relax_d_first_order(Uw, count, required, z0, time_limit_s, on_bound=report)
    else:
        res = relax_conic(Uw, count, required, "D", time_limit_s, scaled=True)
        if not res.accurate:
            fo = relax_d_first_order(Uw, count, required, res.z, time_limit_s, on_bound=report)
            best = fo if fo.logdet_upper <= res.logdet_upper else res
            res = dataclasses.replace(
                best,
                z=fo.z if fo.relaxed_logdet >= res.relaxed_logdet else res.z,
                relaxed_logdet=max(fo.relaxed_logdet, res.relaxed_logdet),
                iterations=res.iterations + fo.iterations,
                elapsed_s=res.elapsed_s + fo.elapsed_s,
                warnings=res.warnings + fo.warnings + (FALLBACK_WARNING,),
                status=fo.status,
                message=fo.message,
            )
    return dataclasses.replace(
        res,
        logdet_upper=res.logdet_upper + shift,
        relaxed_logdet=res.relaxed_logdet + shift,
        criterion="D",
    )


def round_largest(z: np.ndarray, count: int, required: np.ndarray) -> np.ndarray:
    """The required indices, then the (count − |required|) free ones with the largest z."""
    free = np.ones(z.size, dtype=bool)
    free[required] = False
    idx = np.flatnonzero(free)
    k = count - required.size
    top = idx[np.argsort(-z[idx], kind="stable")[:k]]
    return np.concatenate([np.asarray(required, dtype=int), top])
