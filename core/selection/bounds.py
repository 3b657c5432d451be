"""The selection's certificate: the relaxation bound in work coordinates, and as a :class:`Bound`.

D: the conic relaxation when N ≤ :data:`core.relaxation.CONIC_MAX_N` (the one threshold), else
the first-order one, on the already whitened work blocks. E/A: the D bound by the first-order
method, the criterion's bound from the conic solve when N ≤ CONIC_MAX_N, and always from the
weights ``vvᵀ`` / ``X⁻²`` of X(z) and of the selection (valid for any weight, see
:mod:`core.relaxation.certificates`), the best of them.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import cast

import numpy as np

from core.observability import d_efficiency
from core.relaxation import (
    CONIC_MAX_N,
    RelaxationError,
    RelaxationResult,
    a_bound,
    e_bound,
    relaxation,
)
from core.selection.budget import Clock
from core.selection.criteria import _Criterion
from core.selection.linalg import gram, inv_spd
from core.vocabulary import Criterion, Outcome


@dataclass(frozen=True, kw_only=True)
class Bound(Outcome):
    """Certified bound from the convex relaxation (:mod:`core.relaxation`).

    Attributes
    ----------
    logdet_upper : B ≥ ln det(E_SᵀE_S) of every selection S of ``count`` candidates (same units
        as ``SelectionResult.logdet``).
    d_efficiency : ``exp((logdet − B)/L)`` of the returned selection, ≤ its true D-efficiency.
    method : ``"conic"`` (cvxpy + Clarabel) or ``"first_order"`` (spectral projected gradient,
        certified by the Frank–Wolfe-type duality bound (1)).
    relaxed_logdet : the relaxation's objective at its final point z.
    gap : ``logdet_upper − relaxed_logdet`` (how far the relaxation itself was from converged).
    criterion_bound : for E, an upper bound on λ_min(X_S); for A, a lower bound on tr(X_S⁻¹);
        None for D or when not computed.
    criterion_efficiency : selection value over the bound (E) or bound over value (A), in [0, 1].
    status, message, iterations, elapsed_s, warnings : the relaxation's
        (:class:`core.vocabulary.Outcome`).
    """

    logdet_upper: float
    d_efficiency: float
    method: str
    relaxed_logdet: float
    gap: float
    criterion_bound: float | None = None
    criterion_efficiency: float | None = None


def relax_for_selection(
    crit: _Criterion,
    count: int,
    req: np.ndarray,
    clock: Clock,
    sel: np.ndarray | None,
    warnings: list[str],
    on_bound: Callable[[float], None] | None = None,
) -> RelaxationResult | None:
    """The relaxation bound in work coordinates (None, with a warning, if the solver failed).

    The solve gets the time left to the caller's deadline only (none without a time limit):
    its amount of work is otherwise fixed by its iteration cap and tolerance. Stopping at the
    deadline sets ``clock.hit``. ``on_bound`` (D only) receives the first-order method's
    certified work-coordinate bound at each checkpoint (progress).
    """
    U = crit.U
    N = U.shape[0]
    remaining = clock.remaining()
    limit = max(remaining, 0.0) if math.isfinite(remaining) else None
    conic = N <= CONIC_MAX_N
    try:
        if crit.name == "D":
            res = relaxation(
                U,
                count,
                req,
                "D",
                "conic" if conic else "first_order",
                None,
                limit,
                whitened=True,
                on_bound=on_bound,
            )
        elif not conic:
            res = relaxation(U, count, req, "D", "first_order", None, limit)
        else:
            res_c = relaxation(U, count, req, crit.name, "conic", None, limit)
            res_d = relaxation(U, count, req, "D", "first_order", None, limit)
            res = dataclasses.replace(
                res_c,
                logdet_upper=min(res_c.logdet_upper, res_d.logdet_upper),
                relaxed_logdet=res_d.relaxed_logdet,
                iterations=res_c.iterations + res_d.iterations,
                elapsed_s=res_c.elapsed_s + res_d.elapsed_s,
                warnings=res_c.warnings + res_d.warnings,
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
        res = dataclasses.replace(
            res, criterion=cast(Criterion, crit.name), criterion_bound=float(value)
        )
    warnings.extend(res.warnings)
    if res.status == "time_limit":
        clock.hit = True
        warnings.append("relaxation: stopped at the time limit; its bound is valid but looser")
    return res


def to_bound(
    bw: RelaxationResult,
    shift: float,
    logdet: float,
    L: int,
    criterion: str,
    U: np.ndarray,
    sel: np.ndarray,
) -> Bound:
    """Work-coordinate relaxation result → :class:`Bound` in the caller's units (U: the
    caller's blocks)."""
    upper = bw.logdet_upper + shift
    crit_bound = crit_eff = None
    if criterion != "D" and bw.criterion_bound is not None:
        # E/A work coordinates are the caller's times one scalar s = exp(−shift / L).
        s = math.exp(-shift / L)
        X = gram(U, sel)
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
        criterion_bound=crit_bound,
        criterion_efficiency=crit_eff,
        status=bw.status,
        message=bw.message,
        iterations=int(bw.iterations),
        elapsed_s=float(bw.elapsed_s),
        warnings=bw.warnings,
    )
