"""Criterion ``I`` and prior information in the selection package's :func:`select_blocks`.

``select_blocks(U, count, criterion="I", work=W, prior=X0)`` (or ``target_rms_mm=τ`` in place
of ``count``) and ``select_blocks(U, count, criterion="D", prior=X0)`` run here, on the
task-space kernels (:mod:`core.i_optimal`, :mod:`core.i_bound`, :mod:`core.fewest_poses`):

* I: minimize ``tr(W (X0 + Σ_S A_i)⁻¹)``; the result's ``criterion_value`` is that variance
  (mm² for whitened blocks and a W in mm² per parameter unit²), ``predicted_rms_mm`` its root,
  ``predicted_rms_lower_mm`` the root of the certified bound (B1), and the :class:`Bound`
  carries the bound as ``criterion_bound`` and ``bound / value`` as ``criterion_efficiency``;
* D with a prior: maximize ``ln det(X0 + Σ_S A_i)`` (the next best poses); ``logdet`` and the
  certified ``logdet_upper`` (B2) both include the prior.

``work`` is W (L × L) or the work blocks J (P, k, L), W = (1/P) Σ J_pᵀJ_p.
"""

from __future__ import annotations

import functools
import math
import time
from collections.abc import Sequence

import numpy as np

from core.errors import SelectionError
from core.fewest_poses import fewest_poses
from core.i_bound import RelaxationBound, relaxation_bound
from core.i_optimal import select_i
from core.observability import observability_indices
from core.progress import ProgressCallback, Reporter, check_progress
from core.selection.api import SelectionResult, check_count, check_required
from core.selection.bounds import Bound
from core.task_space import work_matrix
from core.vocabulary import Status

#: Share of the time limit the bound may use before the search.
BOUND_SHARE = 0.5
#: Time cap (s) of the bound without a time limit.
BOUND_TIME_S = 8.0


def check_work(work: object, L: int) -> np.ndarray:
    """W (L, L) from W itself or work blocks (P, k, L); ``SelectionError(field="work")``."""
    try:
        arr = np.asarray(work, dtype=float)
    except (TypeError, ValueError):
        raise SelectionError("expected W (L, L) or work blocks (P, k, L)", field="work") from None
    if arr.ndim == 3 and arr.shape[2] == L and arr.shape[0] >= 1:
        W = work_matrix(arr)
    elif arr.shape == (L, L):
        W = (arr + arr.T) * 0.5
    else:
        raise SelectionError(
            f"expected W ({L}, {L}) or work blocks (P, k, {L}), got shape {arr.shape}",
            field="work",
        )
    if not np.all(np.isfinite(W)) or np.linalg.eigvalsh(W)[0] < -1e-9 * max(np.abs(W).max(), 1):
        raise SelectionError("W must be finite and positive semidefinite", field="work")
    return W


def check_prior(prior: object, L: int) -> np.ndarray:
    """X0 (L, L), finite, symmetric PSD; ``SelectionError(field="prior")``."""
    try:
        X0 = np.asarray(prior, dtype=float)
    except (TypeError, ValueError):
        raise SelectionError(f"expected an ({L}, {L}) matrix", field="prior") from None
    if X0.shape != (L, L) or not np.all(np.isfinite(X0)):
        raise SelectionError(f"expected a finite ({L}, {L}) matrix", field="prior")
    X0 = (X0 + X0.T) * 0.5
    if np.linalg.eigvalsh(X0)[0] < -1e-9 * max(np.abs(X0).max(), 1.0):
        raise SelectionError("the prior information must be positive semidefinite", "prior")
    return X0


def select_task_space(
    U: np.ndarray,
    count: int | None,
    *,
    criterion: str,
    work: object | None,
    prior: object | None,
    target_rms_mm: float | None,
    method: str,
    required: Sequence[int],
    time_limit_s: float | None,
    seed: int,
    restarts: int | None,
    names: Sequence[str],
    progress: ProgressCallback | None = None,
) -> SelectionResult:
    """The I / prior-information branch of :func:`core.selection.select_blocks` (``progress``:
    as there; values offered by the I search are −f, mapped back to tr(W C) for I)."""
    start = time.perf_counter()
    reporter = Reporter(check_progress(progress), criterion)
    if criterion == "I":
        reporter.to_caller = _negate
    N, _, L = U.shape
    if criterion not in ("I", "D"):
        raise SelectionError("a prior goes with criterion 'I' or 'D'", field="prior")
    if method == "relaxation":
        raise SelectionError(
            "criteria I and D with a prior run 'auto', 'greedy' or 'exchange'", field="method"
        )
    W = None if work is None else check_work(work, L)
    if criterion == "I" and W is None:
        raise SelectionError("criterion I needs the work matrix W or work blocks", "work")
    X0 = np.zeros((L, L)) if prior is None else check_prior(prior, L)
    if reporter.active:
        reporter.evaluate = functools.partial(task_space_value, U, X0, W, criterion)
    req = check_required(required, N)
    if (count is None) == (target_rms_mm is None) or (criterion == "D" and count is None):
        raise SelectionError("give exactly one of count and target_rms_mm (D: count)", "count")
    warnings: list[str] = []
    count_lower = None
    status: Status
    if target_rms_mm is not None:
        assert W is not None
        few = fewest_poses(U, W, target_rms_mm, prior=X0, required=req, seed=seed)
        if few.count == 0:
            raise SelectionError(
                "the prior information alone already reaches the target; no pose is needed",
                field="target_rms_mm",
            )
        sel, m, count_lower = few.selected, few.count, few.count_lower
        status, iterations, restarts_run = few.status, few.iterations, 0
        reporter.enter("bound")
        b = relaxation_bound(U, m, W=W, prior=X0, required=req, time_limit_s=BOUND_TIME_S)
    else:
        m = check_count(count, N, req.size)
        limit = BOUND_TIME_S if time_limit_s is None else max(BOUND_SHARE * time_limit_s, 1e-3)
        reporter.enter("bound")
        b = relaxation_bound(
            U, m, criterion=criterion, W=W, prior=X0, required=req, time_limit_s=limit
        )
        reporter.set_bound(float(b.bound))
        left = None if time_limit_s is None else max(time_limit_s - b.elapsed_s, 1e-3)
        res = select_i(
            U,
            W,
            m,
            criterion=criterion,
            prior=X0,
            method=method,
            required=req,
            time_limit_s=left,
            seed=seed,
            restarts=restarts,
            z=b.z,
            progress=reporter,
        )
        sel, status, iterations = res.selected, res.status, res.iterations
        restarts_run = res.restarts
        warnings.extend(res.warnings)
    warnings.extend(b.warnings)
    rows = U[sel].reshape(-1, L)
    X1 = X0 + rows.T @ rows
    sign, logdet = np.linalg.slogdet((X1 + X1.T) * 0.5)
    logdet = float(logdet) if sign > 0 else -math.inf
    variance = math.nan
    if W is not None:
        variance = float(np.trace(W @ np.linalg.inv(X1))) if sign > 0 else math.inf
    value = variance if criterion == "I" else logdet
    reporter.phase, reporter.fraction = "done", 1.0
    reporter.emit(
        best=value if math.isfinite(value) else None,
        bound=float(b.bound) if math.isfinite(b.bound) else None,
        iterations=int(iterations),
    )
    return SelectionResult(
        selected=np.asarray(sel, dtype=int),
        parameters=tuple(names),
        unidentifiable=(),
        criterion=criterion,  # type: ignore[arg-type]
        method=method,  # type: ignore[arg-type]
        logdet=logdet,
        indices=observability_indices(rows, int(m)),
        bound=_bound(b, criterion, logdet, variance, L),
        criterion_value=value,
        restarts=restarts_run,
        predicted_rms_mm=math.sqrt(variance) if math.isfinite(variance) else variance,
        predicted_rms_lower_mm=b.rms_lower_mm if criterion == "I" else math.nan,
        count_lower=count_lower,
        status=status,
        message=(
            f"selected {m} of {N} candidates for the work poses (criterion I); the lower bound "
            "is certified"
            if criterion == "I"
            else f"selected {m} of {N} candidates on top of the prior information (criterion D)"
        ),
        iterations=iterations,
        elapsed_s=time.perf_counter() - start,
        warnings=tuple(warnings),
    )


def task_space_value(
    U: np.ndarray, X0: np.ndarray, W: np.ndarray | None, criterion: str, sel: np.ndarray
) -> float:
    """``criterion_value`` of a selection as the result computes it: tr(W (X0 + Σ_S A_i)⁻¹)
    (I) or ln det(X0 + Σ_S A_i) (D)."""
    rows = U[sel].reshape(-1, U.shape[2])
    X1 = X0 + rows.T @ rows
    sign, logdet = np.linalg.slogdet((X1 + X1.T) * 0.5)
    if criterion == "D":
        return float(logdet) if sign > 0 else -math.inf
    assert W is not None
    return float(np.trace(W @ np.linalg.inv(X1))) if sign > 0 else math.inf


def _negate(value: float) -> float:
    return -value


def _bound(b: RelaxationBound, criterion: str, logdet: float, variance: float, L: int) -> Bound:
    if criterion == "I":
        eff = min(1.0, b.bound / variance) if variance > 0 and math.isfinite(variance) else 0.0
        return Bound(
            logdet_upper=math.nan,
            d_efficiency=math.nan,
            method=b.method,
            relaxed_logdet=math.nan,
            gap=b.relaxed - b.bound,
            criterion_bound=b.bound,
            criterion_efficiency=eff,
            status=b.status,
            message=b.message,
            iterations=b.iterations,
            elapsed_s=b.elapsed_s,
            warnings=b.warnings,
        )
    d_eff = math.exp(min(0.0, (logdet - b.bound) / L)) if math.isfinite(logdet) else 0.0
    return Bound(
        logdet_upper=b.bound,
        d_efficiency=d_eff,
        method=b.method,
        relaxed_logdet=b.relaxed,
        gap=b.bound - b.relaxed,
        status=b.status,
        message=b.message,
        iterations=b.iterations,
        elapsed_s=b.elapsed_s,
        warnings=b.warnings,
    )
