"""Pose selection for a robot: its error-propagation blocks, then :func:`select_blocks` (issue 3).

Every candidate pose i with r_i measured rows (6, 3 or 1 by kind) contributes the rows of E
(identified columns, whitened by noise when given) as the block ``U_i``. The identifiable
parameters are computed over all candidates first (:func:`core.identifiability.identify`); the
blocks are built and whitened once.

Joint compliance (core.compliance): a candidate may carry a payload, or a list of K payloads it
is to be measured with (its block then stacks the rows of each, K·r_i rows); with
``compliance=True`` the ``j{i}.compliance`` columns (equation (3)) join the geometric ones, so
that poses whose gravity torques make the compliances observable are chosen.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from typing import cast

import numpy as np

from core.candidates import expand_kinds
from core.compliance import compliant_stacked_jacobian, model_loads
from core.errors import SelectionError
from core.identifiability import identify
from core.jacobian import error_propagation
from core.measurements import Noise, row_layout, rows_per_pose
from core.progress import ProgressCallback
from core.robot import RobotModel
from core.selection.api import DEFAULT_SEED, SelectionResult, select_blocks


@dataclass(frozen=True)
class PoseBlocks:
    """The blocks of a set of candidate poses (caller's units, whitened by noise when given).

    U : (N, r, L), r = max rows per pose, zero rows padding poses that measure fewer.
    parameters : the identified parameter names (the L columns), in column order.
    unidentifiable : parameters the candidates cannot identify (left out).
    kinds : (N,) measurement kind per pose.
    """

    U: np.ndarray
    parameters: tuple[str, ...]
    unidentifiable: tuple[str, ...]
    kinds: np.ndarray


def pose_blocks(
    model: RobotModel,
    q_deg: np.ndarray,
    kinds: str | Sequence[str] = "position",
    parameters: Sequence[str] | None = None,
    noise: Noise | None = None,
    payload_kg: float | Sequence[float] | Sequence[Sequence[float]] | np.ndarray | None = None,
    compliance: bool = False,
) -> PoseBlocks:
    """Validate the candidates once, build E, identify its columns and pack them as blocks.

    ``payload_kg``: None, one number, one per candidate (N,), or K per candidate (N, K) (each
    candidate measured under each of its K payloads); ``compliance``: add the compliance
    columns (module docstring).

    Raises
    ------
    SelectionError : kinds of the wrong length, no or repeated parameters, parameters not
        identifiable from the candidates (``field=`` names it).
    core.errors.ModelError : malformed joint readings or unknown parameter names.
    """
    q = model.check_q(q_deg, where="candidates")
    n = q.shape[0]
    if isinstance(kinds, str):
        kinds_arr = expand_kinds(kinds, n)
    else:
        kinds_list = list(kinds)
        if len(kinds_list) != n:
            raise SelectionError(
                f"expected one measurement kind per candidate ({n}), got {len(kinds_list)}",
                field="kinds",
            )
        kinds_arr = expand_kinds(kinds_list, n, where="kinds")
    names = (
        list(model.parameter_names())
        if parameters is None
        else model.check_parameter_names(parameters, compliance=compliance)
    )
    if compliance and not any(n.endswith(".compliance") for n in names):
        names += model.compliance_names()
    if not names:
        raise SelectionError("expected at least one parameter name", field="parameters")
    if len(set(names)) != len(names):
        raise SelectionError("a parameter is listed twice", field="parameters")
    payload = _payload_table(payload_kg, n)
    if compliance and not np.any(payload > 0):
        raise SelectionError(
            "no candidate carries a payload: the compliances have no effect; give payload_kg",
            field="compliance",
        )
    if payload.shape[1] == 1 and not (compliance or model.has_compliance):
        ep = error_propagation(model, q, cast(Sequence[str], kinds_arr), names, noise)
        E, row_cand = ep.E, ep.row_pose
    else:
        E, row_cand = _loaded_rows(model, q, kinds_arr, names, noise, payload)
    idf = identify(E, names)
    if parameters is not None and idf.dependent:
        details = "; ".join(
            f"{d.name} (= combination of {', '.join(d.combination)})"
            if d.combination
            else f"{d.name} (no effect on these measurements)"
            for d in idf.dependent
        )
        raise SelectionError(
            f"not identifiable from the candidates: {details}; remove them from "
            "parameters or measure more rows per pose",
            field="parameters",
        )
    if idf.rank == 0:
        raise SelectionError("no parameter is identifiable from the candidates", field="parameters")
    cols = [names.index(p) for p in idf.identifiable]
    E = E[:, cols]
    rows = rows_per_pose(kinds_arr) * payload.shape[1]
    starts = np.cumsum(rows) - rows
    offset = np.arange(E.shape[0]) - starts[row_cand]
    U = np.zeros((n, int(rows.max()), len(cols)))
    U[row_cand, offset] = E
    return PoseBlocks(
        U=U,
        parameters=tuple(idf.identifiable),
        unidentifiable=tuple(idf.unidentifiable),
        kinds=kinds_arr,
    )


def _payload_table(payload_kg: object, n: int) -> np.ndarray:
    """Payloads as an (N, K) table, kg (K = 1 for one payload per candidate)."""
    if payload_kg is None:
        return np.zeros((n, 1))
    try:
        table = np.asarray(payload_kg, dtype=float)
    except (TypeError, ValueError):
        raise SelectionError(
            "expected numbers (kg): one, one per candidate, or a list per candidate",
            field="payload_kg",
        ) from None
    if table.ndim == 0:
        table = np.full((n, 1), float(table))
    elif table.ndim == 1:
        table = table[:, None]
    if table.ndim != 2 or table.shape[0] != n or table.shape[1] == 0:
        raise SelectionError(
            f"expected one payload or one list of equal length per candidate ({n}), got shape "
            f"{table.shape}",
            field="payload_kg",
        )
    bad = np.argwhere(~np.isfinite(table) | (table < 0))
    if bad.size:
        i, k = (int(v) for v in bad[0])
        raise SelectionError(
            f"expected a finite mass ≥ 0 kg, got {table[i, k]}", field=f"candidates[{i}].payload_kg"
        )
    return table


def _loaded_rows(
    model: RobotModel,
    q: np.ndarray,
    kinds: np.ndarray,
    names: list[str],
    noise: Noise | None,
    payload: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """E with each candidate repeated under each of its payloads (rows of one candidate
    adjacent), and the candidate of each row."""
    n, k = payload.shape
    q_rep = np.repeat(q, k, axis=0)
    kinds_rep = np.repeat(kinds, k)
    loads = model_loads(model, payload.ravel(), n * k)
    row_pose, row_comp = row_layout(kinds_rep)
    sigma = None if noise is None else noise.row_sigma(row_comp)
    E = compliant_stacked_jacobian(
        model, q_rep, model.compliance_rad(), loads, names, row_pose, row_comp, sigma
    )
    return E, row_pose // k


def select_poses(
    model: RobotModel,
    q_deg: np.ndarray,
    kinds: str | Sequence[str] = "position",
    count: int = 30,
    criterion: str = "D",
    method: str = "auto",
    required: Sequence[int] = (),
    parameters: Sequence[str] | None = None,
    noise: Noise | None = None,
    time_limit_s: float | None = None,
    seed: int | None = DEFAULT_SEED,
    restarts: int | None = None,
    bound: bool | None = None,
    work: object | None = None,
    prior: np.ndarray | None = None,
    measured_q_deg: np.ndarray | None = None,
    measured_kinds: str | Sequence[str] = "position",
    target_rms_mm: float | None = None,
    payload_kg: float | Sequence[float] | Sequence[Sequence[float]] | np.ndarray | None = None,
    compliance: bool = False,
    progress: ProgressCallback | None = None,
) -> SelectionResult:
    """Choose ``count`` of the candidate poses that maximize the observability criterion.

    :func:`pose_blocks`, then :func:`core.selection.select_blocks` on them (see there for
    ``criterion``, ``method``, ``required``, ``time_limit_s``, ``seed``, ``restarts``,
    ``bound``, ``progress``: a :class:`core.progress.Progress` callback).

    Parameters
    ----------
    model : the robot (nominal model; E is linearized at it).
    q_deg : array, shape (N, n), candidate joint readings in degrees.
    kinds : measurement kind per candidate: one kind for all, a cycle such as ``"xyz"``, or a
        sequence of N kinds (CONVENTIONS.md: pose 6 rows, position 3, x/y/z 1).
    count : M, poses to select (required ones included).
    parameters : names to identify (default: every geometric parameter the candidates identify).
    payload_kg, compliance : candidates' payloads and the compliance columns (:func:`pose_blocks`).
    noise : row noise; when given, E is whitened and the indices are dimensionless.
    seed : None means the default seed :data:`~core.selection.api.DEFAULT_SEED`.
    work : criterion ``"I"``: where the robot works — a :class:`core.task_space_selection.
        WorkSpec` (joint values or a TCP box), work joint values (P, n) in degrees, or W / work
        blocks in the identified columns (as :func:`select_blocks` takes them).
    prior, measured_q_deg, measured_kinds : information already measured — X0 in the
        identified columns, or the measured poses (their whitened rows give X0).
    target_rms_mm : I: the fewest poses reaching this RMS over the work poses (``count``
        ignored).

    Returns
    -------
    SelectionResult with ``parameters`` the identified names and ``unidentifiable`` the rest.

    Raises
    ------
    SelectionError
        count out of range, bad ``required``, ``parameters`` not identifiable from the candidates,
        or ``count`` too small to identify the parameters at all (``field=`` names it).
    core.errors.ModelError
        malformed joint readings or unknown parameter names.
    """
    blocks = pose_blocks(model, q_deg, kinds, parameters, noise, payload_kg, compliance)
    W = _work_matrix(model, work, blocks.parameters)
    if measured_q_deg is not None and len(measured_q_deg):
        from core.task_space import prior_information

        X0 = prior_information(model, measured_q_deg, measured_kinds, blocks.parameters, noise)
        prior = X0 if prior is None else prior + X0
    result = select_blocks(
        blocks.U,
        None if target_rms_mm is not None else count,
        criterion=criterion,
        method=method,
        required=required,
        time_limit_s=time_limit_s,
        seed=DEFAULT_SEED if seed is None else seed,
        restarts=restarts,
        bound=bound,
        names=blocks.parameters,
        work=W,
        prior=prior,
        target_rms_mm=target_rms_mm,
        progress=progress,
    )
    return dataclasses.replace(result, unidentifiable=blocks.unidentifiable)


def _work_matrix(
    model: RobotModel, work: object | None, parameters: Sequence[str]
) -> np.ndarray | None:
    """W over the identified columns from a WorkSpec or work joint values; W or work blocks
    pass through (checked by :func:`select_blocks`)."""
    if work is None:
        return None
    from core.task_space import work_region
    from core.task_space_selection import WorkSpec, _work

    if isinstance(work, WorkSpec):
        return _work(model, work, parameters).W
    arr = np.asarray(work, dtype=float)
    if (
        arr.ndim == 2
        and arr.shape[1] == model.n_joints
        and arr.shape
        != (
            len(parameters),
            len(parameters),
        )
    ):
        return work_region(model, arr, parameters).W
    return arr
