"""Which parameters to estimate: start from the identifiable set, change it only on evidence.

A model's nominal values can hide parameters that the real robot exposes (parallel axes at
nominal, a TCP on the last axis): at the estimate, more parameters may be identifiable than at
the start. Identifiable is not the same as worth estimating, though: a parameter that the data
barely determine adds variance to every prediction. So a change of the set is accepted only when
an information criterion over the whitened residuals improves (Schwarz 1978, BIC):

* σ known (the residuals are whitened by the true σ): ``IC = χ² + L · ln m``;
* σ unknown: ``IC = m · ln(RSS / m) + L · ln m``,

with χ² = RSS = Σ r_w², m rows and L parameters; with ``criterion="aic"`` the penalty ``ln m``
is 2 (Akaike 1974). A lower IC is a better model. ``criterion="rank"`` keeps every identifiable
addition that converges (the rank-only growth of earlier versions, kept for comparison).

Rounds (at most :data:`MAX_ROUNDS`):

1. **grow** — the parameters identifiable at the current estimate that add a direction to the
   estimated ones are tried together (one re-fit from the estimate); kept if IC falls and the
   re-fit converged, otherwise the set stays (growth stops).
2. **drop** (``drop=True`` only) — backward elimination on the linearized model: repeatedly the
   parameter whose removal (held at nominal) raises χ² least, by the Wald statistic
   ``Δχ² = δ_Dᵀ (C_DD)⁻¹ δ_D`` of the removed set D (δ = estimate − nominal, C the unscaled
   covariance ``(E_wᵀE_w)⁻¹``, times s² when σ is estimated), while the linearized IC falls; then
   one re-fit, kept if the actual IC falls.

Every re-fit tried is recorded (:class:`Trial`) so that the result can say what was tried.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from core.calibration_problem import CalibrationProblem, Fit, grown_parameters, least_squares_fit
from core.identifiability import identify
from core.vocabulary import Outcome

#: Rounds of grow (and drop) at most.
MAX_ROUNDS = 4
Criterion = Literal["bic", "aic", "rank"]
CRITERIA: tuple[str, ...] = ("bic", "aic", "rank")


@dataclass(frozen=True)
class FitSummary:
    """What the selection needs of one fit.

    names : the estimated parameters, column order.
    rss : Σ r_w², the whitened residual sum of squares at the solution.
    n_rows : m, residual rows.
    converged : the fit met its tolerance.
    iterations : Jacobian evaluations it took.
    delta : (L,), estimate − nominal (internal units).
    unscaled_covariance : (L, L), ``(E_wᵀE_w)⁻¹`` at the solution (NaN if singular).
    state : the fitter's own record of the solution (passed back as a start point).
    message : the fitter's words on how it ended.
    """

    names: tuple[str, ...]
    rss: float
    n_rows: int
    converged: bool
    iterations: int
    delta: np.ndarray
    unscaled_covariance: np.ndarray
    state: Any = None
    message: str = ""


@dataclass(frozen=True)
class Trial:
    """One candidate set: what changed, its criterion, whether it was kept."""

    action: Literal["start", "grow", "drop"]
    changed: tuple[str, ...]
    n_parameters: int
    criterion: float
    converged: bool
    accepted: bool


@dataclass(frozen=True, kw_only=True)
class ModelSelection(Outcome):
    """The selected parameter set, its fit, and every set tried (first: the start)."""

    names: tuple[str, ...]
    fit: FitSummary
    trials: tuple[Trial, ...]
    criterion: Criterion

    def describe(self) -> str:
        """One sentence: what was tried and kept."""
        parts = []
        for t in self.trials[1:]:
            verb = "added" if t.action == "grow" else "dropped"
            kept = "kept" if t.accepted else "rejected"
            why = "" if t.converged else ", did not converge"
            name = self.criterion.upper()
            parts.append(f"{verb} {list(t.changed)} ({name} {t.criterion:.1f}{why}: {kept})")
        start = self.trials[0]
        head = (
            f"started from {start.n_parameters} parameters "
            f"({self.criterion.upper()} {start.criterion:.1f})"
        )
        return head + ("; " + "; ".join(parts) if parts else "; no change tried")


def information_criterion(
    rss: float, n_rows: int, n_params: int, sigma_known: bool, criterion: Criterion = "bic"
) -> float:
    """BIC or AIC of a least-squares fit (module docstring); lower is better. ``"rank"`` (the
    rank-only growth of earlier versions, for comparison) prefers any larger set: −L."""
    if criterion == "rank":
        return -float(n_params)
    penalty = math.log(n_rows) if criterion == "bic" else 2.0
    fit_term = rss if sigma_known else n_rows * math.log(max(rss, 1e-300) / n_rows)
    return fit_term + penalty * n_params


def _wald_drops(
    fit: FitSummary, sigma_known: bool, criterion: Criterion, keep: set[str]
) -> list[str]:
    """Backward elimination on the linearized model (module docstring, step 2)."""
    cov = np.asarray(fit.unscaled_covariance, dtype=float)
    if not np.all(np.isfinite(cov)):
        return []
    m, n = fit.n_rows, len(fit.names)
    s2 = 1.0 if sigma_known else fit.rss / max(m - n, 1)
    penalty = math.log(m) if criterion == "bic" else 2.0
    delta = np.asarray(fit.delta, dtype=float)
    dropped: list[int] = []
    while True:
        best, best_gain = None, 0.0
        for j in range(n):
            if j in dropped or fit.names[j] in keep:
                continue
            d = dropped + [j]
            c = cov[np.ix_(d, d)] * s2
            try:
                chi2 = float(delta[d] @ np.linalg.solve(c, delta[d]))
            except np.linalg.LinAlgError:
                continue
            # Linearized IC change: χ² rises by chi2 (or m·ln(1 + chi2/RSS)), penalty falls.
            rise = chi2 if sigma_known else m * math.log1p(chi2 * s2 / max(fit.rss, 1e-300))
            gain = penalty * len(d) - rise
            if gain > best_gain:
                best, best_gain = j, gain
        if best is None:
            break
        dropped.append(best)
    return [fit.names[j] for j in sorted(dropped)]


def select_model(
    start: Sequence[str],
    fit: Callable[[list[str], FitSummary | None], FitSummary],
    grow: Callable[[FitSummary], list[str]],
    sigma_known: bool,
    criterion: Criterion = "bic",
    drop: bool = False,
    keep: Sequence[str] = (),
    max_rounds: int = MAX_ROUNDS,
) -> ModelSelection:
    """Select the parameter set (module docstring).

    Parameters
    ----------
    start : the identifiable set at nominal.
    fit : ``fit(names, previous)`` fits ``names`` starting from ``previous`` (None: nominal)
        and must already escalate its iteration budget; a result with ``converged=False`` is
        rejected as a change (and kept only as the start).
    grow : names identifiable at a fit's solution that add a direction to its set.
    sigma_known : residuals whitened by the true σ (χ² form of the criterion).
    drop : also try backward elimination (step 2).
    keep : names never dropped.
    """
    t0 = time.perf_counter()
    current = fit(list(start), None)
    ic = information_criterion(
        current.rss, current.n_rows, len(current.names), sigma_known, criterion
    )
    trials = [Trial("start", tuple(start), len(start), ic, current.converged, True)]
    iterations = current.iterations
    protected = set(keep)
    excluded: set[str] = set()  # dropped once: not re-added by growth
    for _ in range(max_rounds):
        changed = False
        added = [n for n in grow(current) if n not in current.names and n not in excluded]
        if added:
            trial = fit(list(current.names) + added, current)
            iterations += trial.iterations
            t_ic = information_criterion(
                trial.rss, trial.n_rows, len(trial.names), sigma_known, criterion
            )
            ok = trial.converged and t_ic < ic
            trials.append(Trial("grow", tuple(added), len(trial.names), t_ic, trial.converged, ok))
            if ok:
                current, ic, changed = trial, t_ic, True
        if drop:
            removed = _wald_drops(current, sigma_known, criterion, protected)
            if removed and len(removed) < len(current.names):
                names = [n for n in current.names if n not in set(removed)]
                trial = fit(names, current)
                iterations += trial.iterations
                t_ic = information_criterion(
                    trial.rss, trial.n_rows, len(trial.names), sigma_known, criterion
                )
                ok = trial.converged and t_ic < ic
                trials.append(Trial("drop", tuple(removed), len(names), t_ic, trial.converged, ok))
                if ok:
                    current, ic, changed = trial, t_ic, True
                    excluded |= set(removed)
        if not changed:
            break
    kept = sum(t.accepted for t in trials[1:])
    return ModelSelection(
        status="converged" if current.converged else "iteration_limit",
        message=(
            f"{len(current.names)} parameters after {len(trials) - 1} change(s) tried, {kept} kept"
        ),
        iterations=iterations,
        elapsed_s=time.perf_counter() - t0,
        names=tuple(current.names),
        fit=current,
        trials=tuple(trials),
        criterion=criterion,
    )


def select_for_problem(
    prob: CalibrationProblem,
    start: Sequence[str],
    max_iterations: int,
    sigma_known: bool,
    criterion: Criterion = "bic",
    drop: bool = False,
) -> tuple[ModelSelection, list[Fit]]:
    """:func:`select_model` on a calibration problem: each set fitted by plain least squares
    from the previous set's solution (parameters not estimated at nominal), growth proposals
    from the identifiability at the solution (:func:`core.calibration_problem.
    grown_parameters`). Returns the selection and every fit made, in order."""
    fits: list[Fit] = []

    def fit(names: list[str], previous: FitSummary | None) -> FitSummary:
        values0 = prob.values0.copy()  # parameters not estimated stay at nominal
        cols = [prob.index[n] for n in names]
        if previous is not None:
            values0[cols] = previous.state[cols]
        out = least_squares_fit(prob, names, values0[cols], values0, "linear", 1.0, max_iterations)
        fits.append(out)
        values = prob.values_for(names, out.theta, values0)
        r_w = prob.raw_values(values) / prob.sigma
        e_w = prob.whitened_jacobian(prob.model_for(values), names)
        _, sv, vt = np.linalg.svd(e_w, full_matrices=False)
        if sv.size < len(names) or sv.min() <= sv.max() * 1e-12:
            cov = np.full((len(names), len(names)), np.nan)
        else:
            cov = (vt.T / sv**2) @ vt
        return FitSummary(
            names=tuple(names),
            rss=float(r_w @ r_w),
            n_rows=prob.n_rows,
            converged=out.converged,
            iterations=out.iterations,
            delta=values[cols] - prob.values0[cols],
            unscaled_covariance=cov,
            state=values,
            message=out.message,
        )

    def grow(summary: FitSummary) -> list[str]:
        at = prob.model_for(summary.state)
        all_names = at.parameter_names()
        ident = identify(prob.whitened_jacobian(at, all_names), all_names)
        if ident.rank <= len(summary.names):
            return []
        return grown_parameters(prob, at, list(summary.names), ident)

    selection = select_model(start, fit, grow, sigma_known, criterion=criterion, drop=drop)
    return selection, fits
