"""Compensation of joint commands (calibration step 4): joint angles that make the calibrated
model reach the targets the nominal model was commanded to.

Targets are TCP frames ``(x, y, z, rx, ry, rz)`` (mm, degrees) or positions ``(x, y, z)`` (mm)
in the base frame, or nominal joint commands ``q_nominal`` meaning "the frame the nominal model
puts the TCP at for q_nominal".

Method: damped least squares (Levenberg–Marquardt) on the joint angles, batched over targets
(one (n × n) solve per target per iteration, ``numpy.linalg.solve`` on the stack):

    (J_wᵀ J_w + λ · tr(J_wᵀ J_w)/n · I) Δq = J_wᵀ e_w,

with e the position error (mm) and, for frame targets, the orientation error δφ
(``R_target ≈ (I + [δφ]×) R(q)``, :func:`core.frames.rotation_error_rad`) scaled by a length
(the robot's reach, mm per rad) so that both weigh alike; J the analytic joint columns
(:func:`core.jacobian.joint_jacobian`: each joint element's column, per rad of a revolute joint
and per mm of a prismatic one). A step is kept only if it lowers the target's error (else λ grows).
The start is the nominal command when there is one (the correction is then small and the
solution stays on the nominal command's branch), otherwise the best of several starts.

A target is ``reachable`` when the solution meets the tolerances, and ``within_limits`` when the
angles (shifted by whole turns towards the start if that helps) lie within the joint limits.
Nothing is clipped or hidden: the angles found are returned with both flags.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import cast

import numpy as np
from scipy.spatial.transform import Rotation

from core.blas import single_threaded_blas
from core.errors import CompensationError
from core.frames import rotation_error_rad, transform_from_frame
from core.jacobian import joint_jacobian
from core.kinematics import forward_kinematics
from core.robot import ModelError, RobotModel
from core.vocabulary import Outcome, Status

#: Starting configurations tried per target when no nominal command is given.
DEFAULT_STARTS = 8
FULL_TURN_DEG = 360.0
HALF_TURN_DEG = 180.0


@dataclass(frozen=True)
class CompensationResult(Outcome):
    """Corrected joint commands.

    Attributes
    ----------
    q_deg : array (T, n), corrected joint angles (degrees).
    residual_mm : array (T,), remaining TCP position error of the calibrated model (mm).
    orientation_residual_deg : array (T,), remaining orientation error (degrees); NaN for
        position targets.
    reachable : array (T,) bool, the tolerances are met.
    within_limits : array (T,) bool, ``q_deg`` is within the joint limits.
    correction_deg : array (T, n), ``q_deg − q_nominal`` as the smallest signed angle in
        [−180, 180) degrees (``q_deg`` itself is the equivalent angle within the limits); NaN
        without commands.

    Outcome fields (:class:`core.vocabulary.Outcome`): ``iterations`` run (the slowest target);
    ``status`` ``"converged"`` (every target reachable and within limits) or ``"partial"``;
    ``message``; ``elapsed_s``; ``warnings`` (unreachable targets, limits, how the starts were
    chosen).
    """

    q_deg: np.ndarray
    residual_mm: np.ndarray
    orientation_residual_deg: np.ndarray
    reachable: np.ndarray
    within_limits: np.ndarray
    correction_deg: np.ndarray


def _reach_mm(model: RobotModel) -> float:
    """A length scale of the arm: Σ |a| + |d| (DH) or the origin offsets (URDF) over joints,
    plus the tool offset (mm)."""
    total = sum(abs(j.a) + abs(j.d) + math.hypot(j.x, j.y, j.z) for j in model.joints)
    total += math.hypot(model.tool.x, model.tool.y, model.tool.z)
    return max(total, 1.0)


def _check_targets(targets: object) -> np.ndarray:
    try:
        arr = np.asarray(targets, dtype=float)
    except (TypeError, ValueError):
        raise CompensationError(
            "expected numbers, shape (T, 6) or (T, 3)", field="targets"
        ) from None
    if arr.ndim == 1:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] not in (3, 6) or arr.shape[0] == 0:
        raise CompensationError(
            f"expected shape (T, 6) frames or (T, 3) positions, got {arr.shape}", field="targets"
        )
    bad = np.argwhere(~np.isfinite(arr))
    if bad.size:
        i, j = (int(v) for v in bad[0])
        raise CompensationError(
            f"expected a finite number, got {arr[i, j]}", field=f"targets[{i}][{j}]"
        )
    return arr


def _errors(
    model: RobotModel, q: np.ndarray, p_t: np.ndarray, r_t: np.ndarray | None, scale: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Weighted error (T, k), position error norm (mm), orientation error (rad, or NaN)."""
    t = forward_kinematics(model, q)
    e_pos = p_t - t[:, :3, 3]
    pos_norm = np.linalg.norm(e_pos, axis=1)
    if r_t is None:
        return e_pos, pos_norm, np.full(q.shape[0], np.nan)
    dphi = rotation_error_rad(r_t, t[:, :3, :3])
    return np.concatenate([e_pos, scale * dphi], axis=1), pos_norm, np.linalg.norm(dphi, axis=1)


def _solve(
    model: RobotModel,
    q0: np.ndarray,
    p_t: np.ndarray,
    r_t: np.ndarray | None,
    tol_mm: float,
    tol_rad: float,
    max_iterations: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """Batched Levenberg–Marquardt on joint readings (rad / mm inside); returns q (deg / mm),
    errors, iterations."""
    # A prismatic joint moves in units of the reach (mm), so that its column weighs like a
    # revolute one (mm per rad) under the common damping; steps convert back to mm.
    scale = _reach_mm(model)
    unit = np.where(model.prismatic(), scale, 1.0)
    to_interface = unit / model.joint_scale()
    orientation = r_t is not None
    q = q0.copy()
    e, pos, ori = _errors(model, q, p_t, r_t, scale)
    cost = np.sum(e**2, axis=1)
    lam = np.full(q.shape[0], 1e-3)
    n = model.n_joints
    eye = np.eye(n)
    iterations = 0

    def done_mask(pos: np.ndarray, ori: np.ndarray) -> np.ndarray:
        ok = pos <= tol_mm
        return ok & (ori <= tol_rad) if orientation else ok

    active = ~done_mask(pos, ori)
    for _ in range(max_iterations):
        if not active.any():
            break
        iterations += 1
        idx = np.flatnonzero(active)
        jac, _ = joint_jacobian(model, q[idx], orientation=orientation)
        jac *= unit
        if orientation:
            jac[:, 3:] *= scale
        jtj = np.einsum("tki,tkj->tij", jac, jac)
        jte = np.einsum("tki,tk->ti", jac, e[idx])
        # Levenberg damping, λ times the mean column norm² (not Marquardt's per-column scaling,
        # which makes a joint with little leverage, e.g. q6 under a short tool, cheap to move):
        # for position targets (fewer equations than joints) the step is then the smallest
        # joint motion, so the correction stays small.
        typical = np.einsum("tii->t", jtj) / n
        a = jtj + (lam[idx] * typical)[:, None, None] * eye
        step = np.linalg.solve(a, jte[..., None])[..., 0]  # rad (mm for prismatic joints)
        trial = q[idx] + step * to_interface
        e_t, pos_t, ori_t = _errors(
            model, trial, p_t[idx], None if r_t is None else r_t[idx], scale
        )
        cost_t = np.sum(e_t**2, axis=1)
        better = cost_t < cost[idx]
        keep = idx[better]
        q[keep], e[keep], pos[keep], ori[keep], cost[keep] = (
            trial[better],
            e_t[better],
            pos_t[better],
            ori_t[better],
            cost_t[better],
        )
        lam[keep] = np.maximum(lam[keep] / 3.0, 1e-12)
        lam[idx[~better]] *= 8.0
        # Stalled targets (damping has grown past any useful step) stop; they stay unreached.
        active = ~done_mask(pos, ori) & (lam < 1e6)
    return q, pos, ori, iterations


#: Largest step along the path from the start frame to the target, per stage (mm, degrees).
STAGE_MM, STAGE_DEG = 25.0, 2.0
MAX_STAGES = 12


def _solve_path(
    model: RobotModel,
    q0: np.ndarray,
    p_t: np.ndarray,
    r_t: np.ndarray | None,
    tol_mm: float,
    tol_rad: float,
    max_iterations: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """Follow targets interpolated from the start's frame to the target (position linearly,
    orientation along the rotation vector), each stage solved from the last: a large correction
    (e.g. a nominal frame several degrees from the calibrated model's) then does not fall into
    a local minimum of the error."""
    t0 = forward_kinematics(model, q0)
    p0 = t0[:, :3, 3]
    dist = float(np.max(np.linalg.norm(p_t - p0, axis=1)))
    phi = None
    stages = dist / STAGE_MM
    if r_t is not None:
        phi = rotation_error_rad(r_t, t0[:, :3, :3])
        stages = max(stages, float(np.degrees(np.max(np.linalg.norm(phi, axis=1)))) / STAGE_DEG)
    n_stages = int(min(max(math.ceil(stages), 1), MAX_STAGES))
    q = q0
    total = 0
    for k in range(1, n_stages + 1):
        s = k / n_stages
        p_s = p0 + s * (p_t - p0)
        r_s = None
        if r_t is not None:
            r_s = (
                Rotation.from_rotvec(s * cast(np.ndarray, phi)).as_matrix() @ t0[:, :3, :3]
                if k < n_stages
                else r_t
            )
        last = k == n_stages
        q, pos, ori, its = _solve(
            model,
            q,
            p_s,
            r_s,
            tol_mm if last else 1e3 * tol_mm,
            tol_rad if last else 1e3 * tol_rad,
            max_iterations,
        )
        total += its
    return q, pos, ori, total


def _wrap_to_limits(
    q: np.ndarray, start: np.ndarray, limits: np.ndarray, prismatic: np.ndarray
) -> np.ndarray:
    """Shift each angle by whole turns into the limits (nearest the start) when possible
    (prismatic readings, mm, are never shifted)."""
    turns = FULL_TURN_DEG * np.arange(-2, 3)[None, :]
    shifts = np.where(prismatic[:, None], 0.0, turns)  # (n, 5)
    cand = q[..., None] + shifts  # (T, n, 5)
    inside = (cand >= limits[None, :, 0, None]) & (cand <= limits[None, :, 1, None])
    dist = np.abs(cand - start[..., None]) + np.where(inside, 0.0, 1e6)
    best = np.argmin(dist, axis=-1)
    return np.take_along_axis(cand, best[..., None], axis=-1)[..., 0]


def _signed_angle_deg(delta: np.ndarray) -> np.ndarray:
    """Angle differences (degrees) as the smallest signed angle, in [−180, 180)."""
    return (delta + HALF_TURN_DEG) % FULL_TURN_DEG - HALF_TURN_DEG


def compensate(
    calibrated: RobotModel,
    targets_frames: np.ndarray | None = None,
    q_nominal_deg: np.ndarray | None = None,
    nominal: RobotModel | None = None,
    tolerance_mm: float = 1e-3,
    max_iterations: int = 50,
    tolerance_deg: float = 1e-4,
    starts: int = DEFAULT_STARTS,
    seed: int | None = 0,
    match: str = "auto",
) -> CompensationResult:
    """Joint angles that make ``calibrated`` reach the targets (module docstring for the method).

    Parameters
    ----------
    calibrated : the calibrated model (e.g. ``CalibrationResult.model``).
    targets_frames : array (T, 6) TCP frames (mm, degrees) or (T, 3) positions (mm), base frame.
        Omitted: the targets are where ``nominal`` puts the TCP for ``q_nominal_deg``.
    q_nominal_deg : array (T, n), nominal joint commands (degrees): the start of the solve, and
        with ``nominal`` and no ``targets_frames`` the definition of the targets.
    nominal : the nominal model (needed when the targets are given as commands only).
    tolerance_mm : position tolerance of a reached target (mm).
    max_iterations : damped least-squares iterations at most.
    tolerance_deg : orientation tolerance of a reached frame target (degrees).
    starts : starting configurations per target when no command is given (the best is kept).
    seed : seed of those starting configurations.
    match : ``"pose"`` (position and orientation), ``"position"`` (TCP position only, e.g. for a
        model calibrated from position data, whose tool orientation is not identified) or
        ``"auto"``: position for (T, 3) targets, pose for frames and for nominal commands.

    Returns
    -------
    CompensationResult

    Raises
    ------
    CompensationError for caller mistakes, naming the field.
    """
    with single_threaded_blas():  # batched small solves: BLAS threads only contend
        return _compensate(
            calibrated,
            targets_frames,
            q_nominal_deg,
            nominal,
            tolerance_mm,
            max_iterations,
            tolerance_deg,
            starts,
            seed,
            match,
        )


def _compensate(
    calibrated: RobotModel,
    targets_frames: np.ndarray | None,
    q_nominal_deg: np.ndarray | None,
    nominal: RobotModel | None,
    tolerance_mm: float,
    max_iterations: int,
    tolerance_deg: float,
    starts: int,
    seed: int | None,
    match: str,
) -> CompensationResult:
    start_time = time.perf_counter()
    warnings: list[str] = []
    if match not in ("auto", "pose", "position"):
        raise CompensationError(
            f"expected 'auto', 'pose' or 'position', got {match!r}", field="match"
        )
    for name, value in (("tolerance_mm", tolerance_mm), ("tolerance_deg", tolerance_deg)):
        if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
            raise CompensationError(f"expected a positive number, got {value!r}", field=name)
    if (
        isinstance(max_iterations, bool)
        or not isinstance(max_iterations, int)
        or max_iterations < 1
    ):
        raise CompensationError(
            f"expected a positive integer, got {max_iterations!r}", field="max_iterations"
        )
    q_cmd = None
    if q_nominal_deg is not None:
        try:
            q_cmd = calibrated.check_q(q_nominal_deg, where="q")
        except ModelError as exc:
            raise CompensationError(exc.message, field=exc.field) from None
    if targets_frames is None:
        if q_cmd is None:
            raise CompensationError(
                "give target frames or positions, or nominal commands q", field="targets"
            )
        if nominal is None:
            raise CompensationError(
                "the nominal model is needed to know where the nominal commands q go",
                field="nominal",
            )
        if nominal.n_joints != calibrated.n_joints:
            raise CompensationError(
                f"has {nominal.n_joints} joints, the calibrated robot {calibrated.n_joints}",
                field="nominal",
            )
        t_target = forward_kinematics(nominal, q_cmd)
        p_t, r_t = t_target[:, :3, 3], t_target[:, :3, :3]
    else:
        targets = _check_targets(targets_frames)
        if q_cmd is not None and q_cmd.shape[0] != targets.shape[0]:
            raise CompensationError(
                f"expected one command per target ({targets.shape[0]}), got {q_cmd.shape[0]}",
                field="q",
            )
        if targets.shape[1] == 6:
            t_target = transform_from_frame(targets)
            p_t, r_t = t_target[:, :3, 3], t_target[:, :3, :3]
        elif match == "pose":
            raise CompensationError(
                "match='pose' needs frames (T, 6) with rx, ry, rz, got positions (T, 3)",
                field="targets",
            )
        else:
            p_t, r_t = targets, None
    if match == "position":
        r_t = None
    n_targets = p_t.shape[0]
    limits = calibrated.joint_limits_deg()
    tol_rad = math.radians(tolerance_deg)

    if q_cmd is not None:
        q, pos, ori, iterations = _solve_path(
            calibrated, q_cmd, p_t, r_t, tolerance_mm, tol_rad, max_iterations
        )
        start = q_cmd
    else:
        if isinstance(starts, bool) or not isinstance(starts, int) or starts < 1:
            raise CompensationError(f"expected a positive integer, got {starts!r}", field="starts")
        rng = np.random.default_rng(seed)
        mid = limits.mean(axis=1)
        inits = [np.broadcast_to(mid, (n_targets, limits.shape[0]))]
        for _ in range(starts - 1):
            inits.append(rng.uniform(limits[:, 0], limits[:, 1], (n_targets, limits.shape[0])))
        q0 = np.concatenate(inits)
        tile = (starts, 1)
        q_all, pos_all, ori_all, iterations = _solve(
            calibrated,
            q0,
            np.tile(p_t, tile),
            None if r_t is None else np.tile(r_t, (starts, 1, 1)),
            tolerance_mm,
            tol_rad,
            max_iterations,
        )
        q_wrapped = _wrap_to_limits(q_all, q0, limits, calibrated.prismatic())
        in_lim = np.all((q_wrapped >= limits[:, 0]) & (q_wrapped <= limits[:, 1]), axis=1)
        ok = pos_all <= tolerance_mm
        if r_t is not None:
            ok &= ori_all <= tol_rad
        # Best start per target: reached and within limits first, then the smallest error.
        score = (
            np.where(ok & in_lim, 0.0, np.where(ok, 1.0, 2.0)) * 1e12
            + pos_all
            + np.nan_to_num(ori_all) * _reach_mm(calibrated)
        ).reshape(starts, n_targets)
        pick = np.argmin(score, axis=0) * n_targets + np.arange(n_targets)
        q, pos, ori, start = q_all[pick], pos_all[pick], ori_all[pick], q0[pick]
        warnings.append(
            f"no nominal commands given: solved from {starts} starting configurations per target "
            "(the solution branch is not controlled; pass q_nominal_deg to stay on a branch)"
        )

    q = _wrap_to_limits(q, start, limits, calibrated.prismatic())
    within = np.all((q >= limits[:, 0]) & (q <= limits[:, 1]), axis=1)
    reachable = pos <= tolerance_mm
    if r_t is not None:
        reachable &= ori <= tol_rad
    n_unreach = int(np.sum(~reachable))
    n_out = int(np.sum(~within))
    if n_unreach:
        warnings.append(
            f"{n_unreach} target(s) not reached within {tolerance_mm} mm"
            + (f" / {tolerance_deg} deg" if r_t is not None else "")
            + f": {np.flatnonzero(~reachable)[:20].tolist()}"
        )
    if n_out:
        warnings.append(
            f"{n_out} solution(s) outside the joint limits: {np.flatnonzero(~within)[:20].tolist()}"
        )
    status: Status = "converged" if n_unreach == 0 and n_out == 0 else "partial"
    # The smallest signed angle: q was shifted by whole turns into the limits, so q − q_cmd can
    # be a turn off (355.5° for a −4.5° correction).
    # (Prismatic readings are mm: their difference as it is.)
    correction = np.full_like(q, np.nan)
    if q_cmd is not None:
        delta = q - q_cmd
        correction = np.where(calibrated.prismatic(), delta, _signed_angle_deg(delta))
    return CompensationResult(
        q_deg=q,
        residual_mm=pos,
        orientation_residual_deg=np.degrees(ori),
        reachable=reachable,
        within_limits=within,
        correction_deg=correction,
        iterations=iterations,
        status=status,
        message=(
            f"{n_targets - n_unreach} of {n_targets} targets reached, {n_targets - n_out} within "
            f"the joint limits, in {iterations} iteration(s)"
        ),
        elapsed_s=time.perf_counter() - start_time,
        warnings=tuple(warnings),
    )
