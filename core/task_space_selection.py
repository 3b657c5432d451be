"""Task-space selection from joint values: the one engine call behind ``criterion: "I"``.

It strings together :mod:`core.task_space` (blocks, work matrix, prior, accuracy map),
:mod:`core.i_bound` (certified bound, relaxed weights), :mod:`core.i_optimal` (the selection,
guided by the weights) or :mod:`core.fewest_poses` (the fewest poses for a target), and
optionally :mod:`core.refine`. Units: joint values in degrees, noise in mm / degrees, the
results in mm.

Figures (CONVENTIONS.md, predicted accuracy): ``predicted_rms_mm = sqrt(tr(W C))`` over the work
poses with ``C = (X0 + E_SᵀE_S)⁻¹`` whitened; ``predicted_rms_lower_mm = sqrt(B)`` with B the
certified bound (B1) on ``tr(W C)`` of every selection of the same count; ``efficiency =
predicted_rms_lower_mm / predicted_rms_mm`` (an RMS ratio in (0, 1]; its square is the
variance ratio).
"""

from __future__ import annotations

import functools
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from core.errors import SelectionError
from core.fewest_poses import fewest_poses
from core.i_bound import RelaxationBound, relaxation_bound
from core.i_optimal import select_i
from core.measurements import Noise
from core.observability import Indices, observability_indices
from core.progress import ProgressCallback, Reporter, check_progress
from core.refine import Refinement, refine_poses
from core.robot import RobotModel
from core.selection.task_space import task_space_value
from core.task_space import (
    AccuracyMap,
    WorkRegion,
    accuracy_map,
    information_blocks,
    predicted_variance,
    prior_information,
    work_poses_in_box,
    work_region,
)
from core.vocabulary import Outcome, Status

#: Share of the time limit the bound may use before the search (the rest is the search's).
BOUND_SHARE = 0.5
#: Time cap of the bound when no time limit is given (s).
BOUND_TIME_S = 8.0
#: Work poses drawn in a TCP box when no count is given.
DEFAULT_BOX_POSES = 200


@dataclass(frozen=True)
class WorkSpec:
    """Where the robot works: joint values (P, n) in degrees, or a TCP box filled with
    ``count`` poses within the joint limits; optional orientation weight (mm per degree)."""

    q_deg: np.ndarray | None = None
    box_min_mm: Sequence[float] | None = None
    box_max_mm: Sequence[float] | None = None
    count: int | None = None
    orientation_mm_per_deg: float | None = None
    seed: int | None = None


@dataclass(frozen=True, kw_only=True)
class TaskSpaceSelection(Outcome):
    """A task-space selection and its predicted accuracy where the robot works.

    Attributes
    ----------
    selected : int array (count,), candidate indices (required first).
    parameters, unidentifiable : identified / left-out parameter names.
    criterion : ``"I"`` or ``"D"``.
    count : poses selected.
    count_lower : with a target: certified floor on the count (else None).
    predicted_rms_mm : ``sqrt(tr(W C))`` over the work poses with prior + selection (nan
        without work poses).
    predicted_rms_lower_mm : I: certified lower bound for any selection of ``count`` poses.
    efficiency : I: lower / predicted (RMS ratio, ≤ 1); nan for D.
    prior_rms_mm : the same figure with the prior alone (inf without enough of it).
    logdet : ``ln det(X0 + E_SᵀE_S)``.
    logdet_upper, d_efficiency : D: the certified bound (B2) and ``exp((logdet − B)/L)``.
    indices : observability indices of the selected poses' whitened rows (without the prior).
    bound : the relaxation behind the lower bound.
    work_q_deg : the work poses used (P, n), degrees (None without work).
    accuracy : the accuracy map (when asked for).
    refinement : the refined joint values of the selected poses (when asked for).
    """

    selected: np.ndarray
    parameters: tuple[str, ...]
    unidentifiable: tuple[str, ...]
    criterion: str
    count: int
    count_lower: int | None
    predicted_rms_mm: float
    predicted_rms_lower_mm: float
    efficiency: float
    prior_rms_mm: float
    logdet: float
    logdet_upper: float
    d_efficiency: float
    indices: Indices
    bound: RelaxationBound
    work_q_deg: np.ndarray | None
    accuracy: AccuracyMap | None
    refinement: Refinement | None
    method: str


def select_for_work(
    model: RobotModel,
    q_deg: np.ndarray,
    kinds: str | Sequence[str],
    work: WorkSpec | None,
    noise: Noise | None,
    *,
    criterion: str = "I",
    count: int | None = None,
    target_rms_mm: float | None = None,
    measured_q_deg: np.ndarray | None = None,
    measured_kinds: str | Sequence[str] = "position",
    required: Sequence[int] = (),
    parameters: Sequence[str] | None = None,
    method: str = "auto",
    time_limit_s: float | None = None,
    seed: int | None = None,
    with_accuracy_map: bool = False,
    refine: bool = False,
    progress: ProgressCallback | None = None,
) -> TaskSpaceSelection:
    """Select ``count`` candidates (or, for I, the fewest reaching ``target_rms_mm``) that
    minimize the predicted TCP error over the work poses (I) or maximize ln det (D), on top of
    the information of poses already measured (``measured_q_deg``: the next best poses).

    Raises
    ------
    SelectionError
        (``noise``) I without noise; (``work``) I without work poses; (``count``) neither or
        both of count and target, or count out of range; (``target_rms_mm``) a target even
        every candidate cannot reach, or one the measured poses already meet; (``work…``) work
        poses outside the joint limits or an empty box.

    ``progress``: a :class:`core.progress.Progress` callback, as for
    :func:`core.selection.select_blocks` (``best``: tr(W C) in mm² for I, ln det for D).
    """
    start = time.perf_counter()
    if criterion not in ("I", "D"):
        raise SelectionError(f"expected 'I' or 'D', got {criterion!r}", field="criterion")
    if criterion == "I" and noise is None:
        raise SelectionError(
            "criterion I predicts the TCP error in mm and needs the measurement noise "
            "(position_mm, orientation_deg)",
            field="noise",
        )
    if (count is None) == (target_rms_mm is None) or (criterion == "D" and count is None):
        raise SelectionError(
            "give exactly one of count and target_rms_mm (D: count)", field="count"
        )
    blk = information_blocks(model, q_deg, kinds, parameters, noise)
    U = blk.U
    N, _, L = U.shape
    region = _work(model, work, blk.parameters) if work is not None else None
    if criterion == "I" and region is None:
        raise SelectionError("criterion I needs the work poses (q) or a TCP box", field="work")
    W = None if region is None else region.W
    X0 = np.zeros((L, L))
    if measured_q_deg is not None and len(measured_q_deg):
        X0 = prior_information(model, measured_q_deg, measured_kinds, blk.parameters, noise)
    req = np.asarray(list(required), dtype=int)
    reporter = Reporter(check_progress(progress), criterion)
    if reporter.active:
        reporter.evaluate = functools.partial(task_space_value, U, X0, W, criterion)
    warnings: list[str] = []
    remaining = None if time_limit_s is None else float(time_limit_s)
    count_lower = None
    status: Status
    if target_rms_mm is not None:
        assert W is not None
        few = fewest_poses(U, W, target_rms_mm, prior=X0, required=req, seed=seed)
        sel, m, count_lower = few.selected, few.count, few.count_lower
        status, iterations = few.status, few.iterations
        if m == 0:
            raise SelectionError(
                f"the measured poses alone already predict {math.sqrt(few.variance_mm2):.4g} mm "
                "over the work poses, within the target; no more poses are needed",
                field="target_rms_mm",
            )
        bound = relaxation_bound(
            U, m, W=W, prior=X0, required=req, time_limit_s=_bound_time(remaining)
        )
    else:
        if isinstance(count, bool) or not isinstance(count, int) or not 1 <= count <= N:
            raise SelectionError(f"expected an integer from 1 to {N}, got {count!r}", "count")
        m = count
        reporter.enter("bound")
        bound = relaxation_bound(
            U,
            m,
            criterion=criterion,
            W=W,
            prior=X0,
            required=req,
            time_limit_s=_bound_time(remaining),
        )
        left = None if remaining is None else max(remaining - bound.elapsed_s, 1e-3)
        reporter.set_bound(float(bound.bound))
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
            z=bound.z,
            progress=reporter,
        )
        sel, status, iterations = res.selected, res.status, res.iterations
        warnings.extend(res.warnings)
    warnings.extend(bound.warnings)
    rows = U[sel].reshape(-1, L)
    X1 = X0 + rows.T @ rows
    sign, logdet = np.linalg.slogdet((X1 + X1.T) * 0.5)
    logdet = float(logdet) if sign > 0 else -math.inf
    predicted = lower = prior_rms = math.nan
    if W is not None:
        predicted = math.sqrt(max(predicted_variance(W, X1), 0.0))
        prior_rms = math.sqrt(predicted_variance(W, X0))
    if criterion == "I":
        lower = bound.rms_lower_mm
        efficiency = min(1.0, lower / predicted) if predicted > 0 else 1.0
        logdet_upper = d_eff = math.nan
    else:
        logdet_upper = bound.bound
        d_eff = math.exp(min(0.0, (logdet - logdet_upper) / L)) if math.isfinite(logdet) else 0.0
        efficiency = math.nan
    final = task_space_value(U, X0, W, criterion, np.asarray(sel, dtype=int))
    reporter.phase, reporter.fraction = "done", 1.0
    reporter.emit(
        best=final if math.isfinite(final) else None,
        bound=float(bound.bound) if math.isfinite(bound.bound) else None,
        iterations=int(iterations),
    )
    amap = accuracy_map(region, X0, X1) if with_accuracy_map and region is not None else None
    refinement = None
    if refine and W is not None and noise is not None:
        kinds_sel = blk.kinds[sel]
        refinement = refine_poses(
            model, np.asarray(q_deg, float)[sel], kinds_sel, blk.parameters, noise, W, X0
        )
    return TaskSpaceSelection(
        selected=np.asarray(sel, dtype=int),
        parameters=blk.parameters,
        unidentifiable=blk.unidentifiable,
        criterion=criterion,
        count=int(m),
        count_lower=count_lower,
        predicted_rms_mm=predicted,
        predicted_rms_lower_mm=lower,
        efficiency=efficiency,
        prior_rms_mm=prior_rms,
        logdet=logdet,
        logdet_upper=logdet_upper,
        d_efficiency=d_eff,
        indices=observability_indices(rows, int(m)),
        bound=bound,
        work_q_deg=None if region is None else region.q_deg,
        accuracy=amap,
        refinement=refinement,
        method=method,
        status=status,
        message=(
            "selected for the work poses; the lower bound is certified by the relaxation"
            if criterion == "I"
            else "selected on top of the measured poses; the logdet bound is certified"
        ),
        iterations=iterations,
        elapsed_s=time.perf_counter() - start,
        warnings=tuple(warnings),
    )


def _work(model: RobotModel, work: WorkSpec, parameters: Sequence[str]) -> WorkRegion:
    if work.q_deg is not None:
        wq = np.asarray(work.q_deg, dtype=float)
    elif work.box_min_mm is not None and work.box_max_mm is not None:
        count = work.count if work.count is not None else DEFAULT_BOX_POSES
        wq = work_poses_in_box(model, work.box_min_mm, work.box_max_mm, count, seed=work.seed)
    else:
        raise SelectionError("give the work poses (q) or a TCP box (min and max)", field="work")
    return work_region(model, wq, parameters, work.orientation_mm_per_deg)


def _bound_time(remaining: float | None) -> float:
    return BOUND_TIME_S if remaining is None else max(BOUND_SHARE * remaining, 1e-3)
