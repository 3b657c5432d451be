"""The relaxation by cvxpy + Clarabel (exponential and PSD cones), for small N and every criterion.

All solver statuses map to ours in one table, :data:`STATUS_MAP` (cvxpy's own
``STATUS_MAP`` pattern); a reduced-accuracy solve is a warning with ``optimal=False``, so the
caller can fall back to the first-order method. The problem is solved on equilibrated, then
whitened blocks (:mod:`core.relaxation.scaling`); the bounds are recomputed from the solver's
point, never taken from its objective, so an inaccurate solve gives a looser, never an invalid,
bound.
"""

from __future__ import annotations

import math
import time
import warnings as warnings_module
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.linalg

from core.errors import SelectionError
from core.relaxation.certificates import a_bound, d_bound, e_bound
from core.relaxation.result import RelaxationError, RelaxationResult
from core.relaxation.scaling import equilibrate, whiten_with_factor
from core.vocabulary import CRITERIA, Outcome, Status

#: Options the conic adapter passes to Clarabel; anything else is rejected by name.
CLARABEL_OPTIONS = ("max_iter", "time_limit", "tol_gap_abs", "tol_gap_rel", "tol_feas", "verbose")

#: cvxpy status → (our status, optimal, warning). ``None`` as our status: a failure, raised
#: as :class:`RelaxationError` with the warning text as its message.
STATUS_MAP: dict[str, tuple[Status | None, bool, str]] = {
    "optimal": ("converged", True, ""),
    "optimal_inaccurate": (
        "converged",
        False,
        "relaxation: Clarabel solved to reduced accuracy (the bound is still certified)",
    ),
    "user_limit": ("iteration_limit", False, "relaxation: Clarabel stopped at a limit"),
    "infeasible": (
        None,
        False,
        "relaxation: infeasible (check count against the candidates and required poses)",
    ),
    "infeasible_inaccurate": (
        None,
        False,
        "relaxation: infeasible (check count against the candidates and required poses)",
    ),
    "unbounded": (None, False, "relaxation: unbounded (the blocks are not positive semidefinite?)"),
    "unbounded_inaccurate": (
        None,
        False,
        "relaxation: unbounded (the blocks are not positive semidefinite?)",
    ),
    "solver_error": (None, False, "relaxation: Clarabel failed (numerical error)"),
}
#: Clarabel's own status (``solver_stats.extra_stats.status``) for cvxpy's ``user_limit``.
CLARABEL_LIMITS: dict[str, Status] = {"MaxIterations": "iteration_limit", "MaxTime": "time_limit"}
#: Smallest time limit handed to Clarabel (it rejects 0).
MIN_TIME_LIMIT_S = 1e-3


@dataclass(frozen=True, kw_only=True)
class ConicSolve(Outcome):
    """How a Clarabel solve ended: ``optimal`` is False for reduced accuracy and limits."""

    optimal: bool


def solve_conic(
    problem: Any, time_limit_s: float | None = None, options: Mapping[str, object] | None = None
) -> ConicSolve:
    """Solve a cvxpy problem with Clarabel; the one place where solver statuses map to ours.

    Raises
    ------
    SelectionError : an option not in :data:`CLARABEL_OPTIONS` (``field="options"``).
    RelaxationError : infeasible, unbounded, numerical failure, or an unknown status.
    """
    import cvxpy as cp

    opts = dict(options or {})
    unknown = sorted(set(opts) - set(CLARABEL_OPTIONS))
    if unknown:
        raise SelectionError(
            f"unknown Clarabel option {unknown[0]!r}; expected one of {list(CLARABEL_OPTIONS)}",
            field="options",
        )
    if time_limit_s is not None:
        opts["time_limit"] = max(float(time_limit_s), MIN_TIME_LIMIT_S)
    opts.setdefault("verbose", False)
    start = time.perf_counter()
    try:
        with warnings_module.catch_warnings(record=True) as caught:
            warnings_module.simplefilter("always")
            problem.solve(solver=cp.CLARABEL, accept_unknown=True, **opts)
    except cp.error.SolverError as exc:
        raise RelaxationError(
            f"relaxation: Clarabel failed ({exc}); hint: use the first-order method "
            "(large N), or check that the candidates identify the parameters"
        ) from exc
    entry = STATUS_MAP.get(str(problem.status))
    if entry is None:
        raise RelaxationError(f"relaxation: Clarabel returned status {problem.status!r}")
    ours, optimal, note = entry
    if ours is None:
        raise RelaxationError(note)
    if problem.status == "user_limit":
        extra = getattr(problem.solver_stats, "extra_stats", None)
        ours = CLARABEL_LIMITS.get(str(getattr(extra, "status", "")), ours)
        note = f"relaxation: Clarabel stopped at its {ours.replace('_', ' ')}"
    noted = tuple(f"relaxation: cvxpy: {w.message}" for w in caught)
    iterations = int(getattr(problem.solver_stats, "num_iters", 0) or 0)
    return ConicSolve(
        status=ours,
        optimal=optimal,
        message=note or "solved to Clarabel's default tolerances",
        iterations=iterations,
        elapsed_s=time.perf_counter() - start,
        warnings=((note,) if note else ()) + (noted if optimal else ()),
    )


def _conic_problem(
    Uw: np.ndarray, count: int, required: np.ndarray, criterion: str, Q: np.ndarray
) -> tuple[Any, Any, Any]:
    """The cvxpy problem on whitened blocks Uw (X = C X̃ Cᵀ, Q = C⁻¹C⁻ᵀ / tr(C⁻¹C⁻ᵀ)).

    D: max ln det X̃ (= ln det X − const). E: max t s.t. X̃ ⪰ t·Q (⇔ X ⪰ t' I). A: min
    ``tr(Gᵀ X̃⁻¹ G)`` with ``GGᵀ = Q`` (∝ tr X⁻¹).
    """
    import cvxpy as cp

    N, r, L = Uw.shape
    A = np.einsum("nri,nrj->nij", Uw, Uw).reshape(N, L * L)
    z = cp.Variable(N)
    Xe = cp.reshape(A.T @ z, (L, L), order="F")
    X = (Xe + Xe.T) / 2
    cons = [cp.sum(z) == count, z >= 0, z <= 1]
    if required.size:
        cons.append(z[required] == 1)
    psd = None
    objective: Any
    if criterion == "D":
        objective = cp.Maximize(cp.log_det(X))
    elif criterion == "E":
        t = cp.Variable()
        psd = X - t * Q >> 0
        cons.append(psd)
        objective = cp.Maximize(t)
    elif criterion == "A":
        G = np.linalg.cholesky(Q)
        objective = cp.Minimize(cp.matrix_frac(G, X))
    else:
        raise SelectionError(
            f"expected one of {list(CRITERIA)}, got {criterion!r}", field="criterion"
        )
    return cp.Problem(objective, cons), z, psd


def relax_conic(
    U: np.ndarray,
    count: int,
    required: Sequence[int] | np.ndarray = (),
    criterion: str = "D",
    time_limit_s: float | None = None,
    options: Mapping[str, object] | None = None,
    *,
    scaled: bool = False,
) -> RelaxationResult:
    """The relaxation for ``criterion`` by cvxpy + Clarabel, with certified bounds at its z.

    Solved on blocks equilibrated (unit diagonal of ΣA_i) then whitened; the logdet bound (1) is
    computed from the solver's point (clipped to [0, 1]) in the equilibrated coordinates and
    shifted back by the scaling's log-determinant (exact: (1) is invariant under congruence up
    to that shift). For E the better of the PSD dual (mapped back, ``Z = C⁻ᵀZ̃C⁻¹``) and
    ``vvᵀ`` (v: eigenvector of λ_min X(z)), for A ``tr(X⁻¹)²/S(X⁻²)``, both in U's units.
    ``warnings`` says when the solve was not optimal (reduced accuracy or a limit).
    ``scaled``: U is already whitened (``(M/N) Σ A_i = I``, e.g. selection's work blocks), so
    neither equilibration nor whitening is repeated.
    """
    start = time.perf_counter()
    N, r, L = U.shape
    req = np.asarray(required, dtype=int)
    if scaled:
        Ue, Uw, shift_e, C, d = U, U, 0.0, np.eye(L), np.ones(L)
    else:
        Ue, shift_e = equilibrate(U)  # Ue = U diag(1/d)
        Uw, _, C = whiten_with_factor(Ue, count)
        d = np.sqrt(np.einsum("nrl,nrl->l", U, U))
    # X = T X̃ Tᵀ with T = diag(d) C: the E and A objectives are posed on X (the caller's units)
    Tinv = scipy.linalg.solve_triangular(C, np.eye(L), lower=True) / d[None, :]
    Q = Tinv @ Tinv.T
    Q = (Q + Q.T) / (2.0 * np.trace(Q))
    problem, zvar, psd = _conic_problem(Uw, count, req, criterion, Q)
    solve = solve_conic(problem, time_limit_s, options)
    if zvar.value is None:
        raise RelaxationError("relaxation: Clarabel returned no point; hint: use the first-order")
    z = np.clip(np.asarray(zvar.value, dtype=float), 0.0, 1.0)
    z[req] = 1.0
    Xe = np.einsum("n,nri,nrj->ij", z, Ue, Ue)
    Xe = (Xe + Xe.T) * 0.5
    sign, relaxed = np.linalg.slogdet(Xe)
    relaxed = float(relaxed) + shift_e if sign > 0 else -math.inf
    upper = d_bound(Ue, Xe, count, req) + shift_e
    crit_bound = None
    if criterion in ("E", "A"):
        X = Xe * np.outer(d, d)
        if criterion == "E":
            w, v = np.linalg.eigh(X)
            crit_bound = e_bound(U, np.outer(v[:, 0], v[:, 0]), count, req)
            if psd is not None and psd.dual_value is not None:
                Z = Tinv.T @ np.asarray(psd.dual_value) @ Tinv  # tr(Z̃X̃) = tr(Z X)
                crit_bound = min(crit_bound, e_bound(U, Z, count, req))
        else:
            crit_bound = a_bound(U, X, count, req)
    return RelaxationResult(
        z=z,
        logdet_upper=upper,
        relaxed_logdet=relaxed,
        method="conic",
        criterion=criterion,  # type: ignore[arg-type]
        criterion_bound=crit_bound,
        status=solve.status,
        message=solve.message,
        iterations=solve.iterations,
        elapsed_s=time.perf_counter() - start,
        warnings=solve.warnings,
        accurate=solve.optimal,
    )
