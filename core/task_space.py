"""Task space: where the robot works, and how accurate a calibration predicts it there (issue 13).

The task-space criterion ``I`` (CONVENTIONS.md, "Predicted accuracy") weighs the parameter
covariance after calibration by the poses the robot works at:

    W = (1/P) Σ_p J_pᵀ J_p,      predicted RMS² = tr(W C),   C = (E_Sᵀ E_S)⁻¹        (I1)

with J_p the 3 × L position block (mm per parameter unit) of work pose p and E_S the whitened
rows of the measured poses (Cramér–Rao). Optionally the orientation error joins each work pose's
error with a weight ρ in mm per degree: J_p gains the rows ``ρ · (180/π) · J_p^δφ`` (δφ in rad),
so a 1° orientation error counts as ρ mm.

This module builds W and the work blocks J (from joint values checked against the joint limits,
or from a TCP box sampled within them with :func:`core.candidates.generate_candidates`), the
whitened information blocks U (N, r, L) the selection uses, the prior information X0 of poses
already measured, and the predictions (RMS over the work poses, the TCP standard deviation at
each work pose: the accuracy map). Everything here is in mm and radians inside; joint values
in degrees at the interface.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import cast

import numpy as np

from core.candidates import expand_kinds, generate_candidates
from core.errors import InputError, SelectionError
from core.identifiability import identify
from core.jacobian import error_propagation, pose_jacobian
from core.measurements import Noise, rows_per_pose
from core.robot import RobotModel

#: Largest number of work poses accepted (W is a mean; more poses only cost time).
MAX_WORK_POSES = 100_000
#: Degrees per radian: orientation work rows are weighted in mm per degree.
_DEG_PER_RAD = 180.0 / math.pi
#: Relative tolerance of the joint-limit check of work poses (rounding of degree values).
_LIMIT_TOL_DEG = 1e-9


@dataclass(frozen=True)
class WorkRegion:
    """The poses the robot works at, as the criterion sees them.

    Attributes
    ----------
    q_deg : array, shape (P, n), work joint values, degrees.
    tcp_mm : array, shape (P, 3), their nominal TCP positions, base frame, mm.
    J : array, shape (P, k, L), work blocks: k = 3 position rows (mm per parameter unit), or 6
        with the orientation rows weighted (mm per degree × degrees per rad).
    W : array, shape (L, L), ``(1/P) Σ_p J_pᵀ J_p`` (I1).
    parameters : the L column names.
    orientation_mm_per_deg : the orientation weight ρ, or None for position only.
    """

    q_deg: np.ndarray
    tcp_mm: np.ndarray
    J: np.ndarray
    W: np.ndarray
    parameters: tuple[str, ...]
    orientation_mm_per_deg: float | None


@dataclass(frozen=True)
class InformationBlocks:
    """Per-pose information blocks of measured (or candidate) poses, identified columns only.

    Attributes
    ----------
    U : array, shape (N, r, L): pose i's whitened rows of E (r = most rows of any kind, shorter
        blocks zero-padded); ``A_i = U_iᵀU_i``.
    parameters : the L identified parameter names, in column order.
    unidentifiable : the names left out (dependent on the others over these poses).
    kinds : array (N,), each pose's measurement kind.
    """

    U: np.ndarray
    parameters: tuple[str, ...]
    unidentifiable: tuple[str, ...]
    kinds: np.ndarray


def check_work_q(model: RobotModel, q_deg: object, field: str = "work.q") -> np.ndarray:
    """Work joint values as float64 (P, n), degrees, each within the joint limits.

    Raises
    ------
    InputError
        (``field``) not numbers of the right shape, no pose, too many, or a value outside the
        joint limits (the first offending pose and joint are named).
    """
    try:
        q = model.check_q(q_deg, where=field)
    except ValueError as exc:  # ModelError: "field[...]: message"
        where, _, message = str(exc).partition(": ")
        raise InputError(message or str(exc), field=where if message else field) from None
    if q.shape[0] == 0:
        raise InputError("expected at least one work pose", field=field)
    if q.shape[0] > MAX_WORK_POSES:
        raise InputError(
            f"{q.shape[0]} work poses given, at most {MAX_WORK_POSES} are accepted", field=field
        )
    limits = model.joint_limits_deg()
    outside = (q < limits[:, 0] - _LIMIT_TOL_DEG) | (q > limits[:, 1] + _LIMIT_TOL_DEG)
    if outside.any():
        pose, joint = (int(v) for v in np.argwhere(outside)[0])
        lo, hi = limits[joint]
        raise InputError(
            f"joint {joint + 1} of work pose {pose} is {q[pose, joint]:g}°, outside its limits "
            f"[{lo:g}, {hi:g}]°",
            field=f"{field}[{pose}][{joint}]",
        )
    return q


def work_poses_in_box(
    model: RobotModel,
    box_min_mm: Sequence[float],
    box_max_mm: Sequence[float],
    count: int,
    seed: int | None = None,
    field: str = "work.box",
) -> np.ndarray:
    """``count`` joint readings within the joint limits whose nominal TCP lies in the box.

    Quasi-random (Sobol', :func:`core.candidates.generate_candidates`); degrees, (P, n).

    Raises
    ------
    InputError
        (``field``.min/max/count) malformed box or count, or no pose of the robot reaches the box.
    """
    if isinstance(count, bool) or not isinstance(count, int | np.integer) or count < 1:
        raise InputError(f"expected a positive integer, got {count!r}", field=f"{field}.count")
    if count > MAX_WORK_POSES:
        raise InputError(
            f"{count} work poses asked for, at most {MAX_WORK_POSES}", field=f"{field}.count"
        )
    try:
        cand = generate_candidates(
            model, int(count), "position", seed=seed, box_min_mm=box_min_mm, box_max_mm=box_max_mm
        )
    except InputError as exc:  # generate_candidates names box, box.min, box.max or count
        sub = exc.field or "box"
        name = f"{field}{sub[3:]}" if sub.startswith("box") else f"{field}.{sub}"
        raise InputError(exc.message, field=name) from None
    except ValueError as exc:  # older messages: "box.min: …"
        text = str(exc)
        name, _, message = text.partition(": ")
        sub = name if name in ("box.min", "box.max") else "box"
        raise InputError(message or text, field=f"{field}{sub[3:]}") from None
    if cand.generated == 0:
        raise InputError(
            f"no pose within the joint limits puts the TCP inside the box (after {cand.draws} "
            "draws); move or enlarge it",
            field=field,
        )
    return cand.q_deg


def work_region(
    model: RobotModel,
    q_deg: object,
    parameters: Sequence[str],
    orientation_mm_per_deg: float | None = None,
    field: str = "work.q",
) -> WorkRegion:
    """W (I1) and the work blocks J over the work poses ``q_deg`` (degrees, within limits).

    Parameters
    ----------
    model : the robot (linearized at its own parameter values).
    q_deg : array, shape (P, n), work joint values, degrees.
    parameters : the L column names (the identified parameters of the selection).
    orientation_mm_per_deg : ρ > 0 to weigh the orientation error in (mm per degree), or None.
    field : the input field named in errors.
    """
    q = check_work_q(model, q_deg, field)
    rho = None
    if orientation_mm_per_deg is not None:
        rho = _positive(orientation_mm_per_deg, "work.orientation_mm_per_deg")
    J, tcp = pose_jacobian(model, q, list(parameters), orientation=rho is not None)
    if rho is not None:
        J = J.copy()
        J[:, 3:] *= rho * _DEG_PER_RAD
    return WorkRegion(
        q_deg=q,
        tcp_mm=tcp,
        J=J,
        W=work_matrix(J),
        parameters=tuple(parameters),
        orientation_mm_per_deg=rho,
    )


def work_matrix(J: np.ndarray) -> np.ndarray:
    """``W = (1/P) Σ_p J_pᵀJ_p`` (I1) for work blocks J (P, k, L), symmetric (L, L)."""
    J = np.asarray(J, dtype=float)
    flat = J.reshape(-1, J.shape[2])
    W = (flat.T @ flat) / J.shape[0]
    return (W + W.T) * 0.5


def information_blocks(
    model: RobotModel,
    q_deg: np.ndarray,
    kinds: str | Sequence[str],
    parameters: Sequence[str] | None,
    noise: Noise | None,
    field: str = "candidates",
) -> InformationBlocks:
    """Whitened rows of E per pose, on the parameters these poses identify.

    With ``parameters`` given every one must be identifiable (else :class:`SelectionError`
    naming ``parameters``); without, all geometric parameters minus the dependent ones.
    """
    q = model.check_q(q_deg, where=field)
    kinds_arr = expand_kinds(kinds, q.shape[0]) if isinstance(kinds, str) else None
    if kinds_arr is None:
        kinds_arr = expand_kinds(list(kinds), q.shape[0], where="kinds")
        if len(kinds_arr) != q.shape[0] or len(list(kinds)) != q.shape[0]:
            raise SelectionError(
                f"expected one measurement kind per pose ({q.shape[0]})", field="kinds"
            )
    names = list(model.parameter_names()) if parameters is None else list(parameters)
    if parameters is not None:
        names = model.check_parameter_names(names)
    ep = error_propagation(model, q, cast(Sequence[str], kinds_arr), names, noise)
    idf = identify(ep.E, names)
    if parameters is not None and idf.dependent:
        raise SelectionError(
            "not identifiable from the poses: " + ", ".join(d.name for d in idf.dependent),
            field="parameters",
        )
    if idf.rank == 0:
        raise SelectionError("no parameter is identifiable from the poses", field="parameters")
    cols = [names.index(p) for p in idf.identifiable]
    return InformationBlocks(
        U=blocks_from_rows(np.asarray(ep.E[:, cols]), ep.row_pose, kinds_arr),
        parameters=tuple(idf.identifiable),
        unidentifiable=tuple(idf.unidentifiable),
        kinds=kinds_arr,
    )


def blocks_from_rows(E: np.ndarray, row_pose: np.ndarray, kinds: np.ndarray) -> np.ndarray:
    """Stacked rows E (m, L) with their pose index → zero-padded blocks U (N, r, L)."""
    rows = rows_per_pose(kinds)
    starts = np.cumsum(rows) - rows
    U = np.zeros((len(kinds), int(rows.max()), E.shape[1]))
    U[row_pose, np.arange(E.shape[0]) - starts[row_pose]] = E
    return U


def prior_information(
    model: RobotModel,
    q_deg: np.ndarray,
    kinds: str | Sequence[str],
    parameters: Sequence[str],
    noise: Noise | None,
    field: str = "measured",
) -> np.ndarray:
    """``X0 = E_measᵀ E_meas`` (L, L) of poses already measured (may be singular); whitened
    by ``noise`` as the candidates' blocks are (None: unwhitened, as they are then)."""
    q = model.check_q(q_deg, where=f"{field}.q")
    if q.shape[0] == 0:
        return np.zeros((len(parameters), len(parameters)))
    kinds_arr = expand_kinds(kinds if isinstance(kinds, str) else list(kinds), q.shape[0])
    ep = error_propagation(model, q, cast(Sequence[str], kinds_arr), list(parameters), noise)
    X0 = ep.E.T @ ep.E
    return (X0 + X0.T) * 0.5


def predicted_variance(W: np.ndarray, X: np.ndarray) -> float:
    """``tr(W X⁻¹)`` (mm², I1); +inf when X is not positive definite."""
    try:
        c = np.linalg.cholesky((X + X.T) * 0.5)
    except np.linalg.LinAlgError:
        return math.inf
    Linv = np.linalg.solve(c, np.eye(X.shape[0]))
    return float(np.sum((Linv @ W) * Linv))  # tr(L⁻ᵀL⁻¹W) = Σ (L⁻¹W) ∘ L⁻¹


def predicted_rms_mm(W: np.ndarray, X: np.ndarray) -> float:
    """Predicted RMS TCP error over the work poses, ``sqrt(tr(W X⁻¹))`` mm (I1)."""
    return math.sqrt(max(predicted_variance(W, X), 0.0))


def tcp_std_mm(J: np.ndarray, X: np.ndarray) -> np.ndarray:
    """Predicted TCP standard deviation at each work pose, ``sqrt(tr(J_p X⁻¹ J_pᵀ))`` (P,) mm;
    +inf everywhere when X is not positive definite (the accuracy map, I1 per pose)."""
    try:
        c = np.linalg.cholesky((X + X.T) * 0.5)
    except np.linalg.LinAlgError:
        return np.full(J.shape[0], math.inf)
    # tr(J X⁻¹ Jᵀ) = ‖L⁻¹Jᵀ‖²_F, one triangular solve for all poses' rows
    flat = J.reshape(-1, J.shape[2])
    V = np.linalg.solve(c, flat.T)  # (L, P k)
    var = np.sum(V * V, axis=0).reshape(J.shape[0], J.shape[1]).sum(axis=1)
    return np.sqrt(var)


@dataclass(frozen=True)
class AccuracyMap:
    """Predicted TCP standard deviation at each work pose (mm), before and after a selection.

    Attributes
    ----------
    tcp_mm : array (P, 3), the work poses' nominal TCP positions.
    std_before_mm : array (P,), with the prior information only (+inf without enough of it).
    std_after_mm : array (P,), with the prior and the selected poses.
    """

    tcp_mm: np.ndarray
    std_before_mm: np.ndarray
    std_after_mm: np.ndarray


def accuracy_map(work: WorkRegion, X_before: np.ndarray, X_after: np.ndarray) -> AccuracyMap:
    """The accuracy map of a selection: :func:`tcp_std_mm` at every work pose for the prior
    information ``X_before`` and for ``X_after`` = prior + the selection's ``Σ A_i``."""
    return AccuracyMap(
        tcp_mm=work.tcp_mm,
        std_before_mm=tcp_std_mm(work.J, X_before),
        std_after_mm=tcp_std_mm(work.J, X_after),
    )


def nearest_work_poses(tcp_mm: np.ndarray, fraction: float) -> np.ndarray:
    """Indices of the ``fraction`` of poses whose TCP is nearest the median TCP (a compact
    work region; the benchmark's and the issue's choice)."""
    centre = np.median(tcp_mm, axis=0)
    k = max(1, int(round(fraction * tcp_mm.shape[0])))
    dist = np.linalg.norm(tcp_mm - centre, axis=1)
    return np.sort(np.argsort(dist, kind="stable")[:k])


def _positive(value: object, field: str) -> float:
    try:
        out = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise InputError(f"expected a positive number, got {value!r}", field=field) from None
    if not math.isfinite(out) or out <= 0:
        raise InputError(f"expected a positive number, got {out}", field=field)
    return out
