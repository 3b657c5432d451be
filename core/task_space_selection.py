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
from core.refine import Refinement, refine_poses
from core.robot import RobotModel
from core.task_space import (
    AccuracyMap,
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
    count : poses selected.
    count_lower : with a target: certified floor on the count (else None).
    predicted_rms_mm : ``sqrt(tr(W C))`` over the work poses with prior + selection.
    predicted_rms_lower_mm : certified lower bound for any selection of ``count`` poses.
    efficiency : lower / predicted (RMS ratio, ≤ 1).
    prior_rms_mm : the same figure with the prior alone (inf without enough of it).
    indices : observability indices of the selected poses' whitened rows (without the prior).
    bound : the relaxation behind the lower bound.
    work_q_deg : the work poses used (P, n), degrees.
    accuracy : the accuracy map (when asked for).
    refinement : the refined joint values of the selected poses (when asked for).
    """

    selected: np.ndarray
    parameters: tuple[str, ...]
    unidentifiable: tuple[str, ...]
    count: int
    count_lower: int | None
    predicted_rms_mm: float
    predicted_rms_lower_mm: float
    efficiency: float
    prior_rms_mm: float
    indices: Indices
    bound: RelaxationBound
    work_q_deg: np.ndarray
    accuracy: AccuracyMap | None
    refinement: Refinement | None
    method: str


def select_for_work(
    model: RobotModel,
    q_deg: np.ndarray,
    kinds: str | Sequence[str],
    work: WorkSpec,
    noise: Noise | None,
    *,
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
) -> TaskSpaceSelection:
    """Select ``count`` candidates (or the fewest reaching ``target_rms_mm``) that minimize the
    predicted TCP error over the work poses, given poses already measured.

    Raises
    ------
    SelectionError
        (``noise``) missing noise; (``count``) neither or both of count and target, or count
        out of range; (``target_rms_mm``) a target even every candidate cannot reach;
        (``work…``) work poses outside the joint limits or an empty box.
    """
    start = time.perf_counter()
    if noise is None:
        raise SelectionError(
            "criterion I predicts the TCP error in mm and needs the measurement noise "
            "(position_mm, orientation_deg)",
            field="noise",
        )
    if (count is None) == (target_rms_mm is None):
        raise SelectionError("give exactly one of count and target_rms_mm", field="count")
    blk = information_blocks(model, q_deg, kinds, parameters, noise)
    U = blk.U
    N = U.shape[0]
    if work.q_deg is not None:
        wq = np.asarray(work.q_deg, dtype=float)
    elif work.box_min_mm is not None or work.box_max_mm is not None:
        wq = work_poses_in_box(
            model,
            work.box_min_mm,  # type: ignore[arg-type]
            work.box_max_mm,  # type: ignore[arg-type]
            work.count if work.count is not None else 200,
            seed=work.seed,
        )
    else:
        raise SelectionError("give the work poses (q) or a TCP box", field="work")
    region = work_region(model, wq, blk.parameters, work.orientation_mm_per_deg)
    L = len(blk.parameters)
    X0 = np.zeros((L, L))
    if measured_q_deg is not None and len(measured_q_deg):
        X0 = prior_information(model, measured_q_deg, measured_kinds, blk.parameters, noise)
    req = np.asarray(list(required), dtype=int)
    warnings: list[str] = []
    remaining = None if time_limit_s is None else float(time_limit_s)
    count_lower = None
    if target_rms_mm is not None:
        few = fewest_poses(U, region.W, target_rms_mm, prior=X0, required=req, seed=seed)
        sel, m, count_lower = few.selected, few.count, few.count_lower
        status: Status = few.status
        iterations = few.iterations
        if m == 0:
            raise SelectionError(
                f"the measured poses alone already predict {math.sqrt(few.variance_mm2):.4g} mm "
                "over the work poses, within the target; no more poses are needed",
                field="target_rms_mm",
            )
        bound = relaxation_bound(
            U, m, W=region.W, prior=X0, required=req, time_limit_s=_bound_time(remaining)
        )
    else:
        if isinstance(count, bool) or not isinstance(count, int) or not 1 <= count <= N:
            raise SelectionError(f"expected an integer from 1 to {N}, got {count!r}", "count")
        m = count
        bound = relaxation_bound(
            U, m, W=region.W, prior=X0, required=req, time_limit_s=_bound_time(remaining)
        )
        left = None if remaining is None else max(remaining - bound.elapsed_s, 1e-3)
        res = select_i(
            U,
            region.W,
            m,
            prior=X0,
            method=method,
            required=req,
            time_limit_s=left,
            seed=seed,
            z=bound.z,
        )
        sel, status, iterations = res.selected, res.status, res.iterations
        warnings.extend(res.warnings)
    warnings.extend(bound.warnings)
    rows = U[sel].reshape(-1, L)
    X1 = X0 + rows.T @ rows
    variance = float(np.trace(region.W @ np.linalg.inv(X1)))
    predicted = math.sqrt(max(variance, 0.0))
    lower = bound.rms_lower_mm
    prior_var = predicted_variance(region.W, X0)
    amap = accuracy_map(region, X0, X1) if with_accuracy_map else None
    refinement = None
    if refine:
        kinds_sel = blk.kinds[sel]
        refinement = refine_poses(
            model, np.asarray(q_deg, float)[sel], kinds_sel, blk.parameters, noise, region.W, X0
        )
    return TaskSpaceSelection(
        selected=np.asarray(sel, dtype=int),
        parameters=blk.parameters,
        unidentifiable=blk.unidentifiable,
        count=int(m),
        count_lower=count_lower,
        predicted_rms_mm=predicted,
        predicted_rms_lower_mm=lower,
        efficiency=min(1.0, lower / predicted) if predicted > 0 else 1.0,
        prior_rms_mm=math.sqrt(prior_var) if math.isfinite(prior_var) else math.inf,
        indices=observability_indices(rows, int(m)),
        bound=bound,
        work_q_deg=region.q_deg,
        accuracy=amap,
        refinement=refinement,
        method=method,
        status=status,
        message="selected for the work poses; the lower bound is certified by the relaxation",
        iterations=iterations,
        elapsed_s=time.perf_counter() - start,
        warnings=tuple(warnings),
    )


def _bound_time(remaining: float | None) -> float:
    return BOUND_TIME_S if remaining is None else max(BOUND_SHARE * remaining, 1e-3)
