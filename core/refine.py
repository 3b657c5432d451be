"""Continuous refinement of selected poses: move their joint values locally to lower tr(W C).

After a discrete selection (:mod:`core.i_optimal`) the selected poses' joint values q_i are
moved, each within its joint limits and within ± ``step_deg`` of where it started (a local
move, so the pose stays near a candidate the cell accepted), to minimize

    f(q) = tr(W X(q)⁻¹),   X(q) = X0 + Σ_i U_i(q_i)ᵀ U_i(q_i)                        (R1)

by L-BFGS-B (scipy.optimize). The gradient is analytic in X and finite-difference in the
kinematics: ``∂f/∂q_ik = −tr(Z ∂A_i/∂q_ik) = −2 tr(U_i Z ∂U_iᵀ/∂q_ik)``, ``Z = X⁻¹WX⁻¹``, with
``∂U_i/∂q_ik`` by central differences of the error-propagation rows (one batched Jacobian of
2·M·n poses per gradient).
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import cast

import numpy as np
import scipy.optimize

from core.errors import SelectionError
from core.jacobian import error_propagation
from core.measurements import Noise
from core.robot import RobotModel
from core.task_space import blocks_from_rows
from core.vocabulary import Outcome, Status

#: Default largest move of a joint value (degrees).
DEFAULT_STEP_DEG = 10.0
#: Central-difference step of the kinematics (degrees).
FD_STEP_DEG = 1e-4
#: L-BFGS-B iteration cap.
MAX_ITER = 200


@dataclass(frozen=True, kw_only=True)
class Refinement(Outcome):
    """Refined joint values of selected poses and the gain.

    Attributes
    ----------
    q_deg : array (M, n), the refined joint values, degrees (within limits and the step).
    variance_before_mm2, variance_after_mm2 : (R1) at the start and at the end, mm².
    gain : ``1 − sqrt(after / before)``, the relative reduction of the predicted RMS.
    """

    q_deg: np.ndarray
    variance_before_mm2: float
    variance_after_mm2: float
    gain: float


class _Objective:
    def __init__(
        self,
        model: RobotModel,
        kinds: np.ndarray,
        parameters: Sequence[str],
        noise: Noise,
        W: np.ndarray,
        X0: np.ndarray,
    ) -> None:
        self.model, self.kinds, self.parameters, self.noise = model, kinds, list(parameters), noise
        self.W, self.X0 = W, X0

    def blocks(self, q_deg: np.ndarray, kinds: np.ndarray) -> np.ndarray:
        ep = error_propagation(
            self.model, q_deg, cast(Sequence[str], kinds), self.parameters, self.noise
        )
        return blocks_from_rows(np.asarray(ep.E), ep.row_pose, kinds)

    def value(self, x: np.ndarray) -> float:
        q = x.reshape(len(self.kinds), -1)
        U = self.blocks(q, self.kinds)
        X = self.X0 + np.einsum("nri,nrj->ij", U, U)
        try:
            return float(np.trace(self.W @ np.linalg.inv(X)))
        except np.linalg.LinAlgError:
            return math.inf

    def value_grad(self, x: np.ndarray) -> tuple[float, np.ndarray]:
        """(R1) and its gradient with respect to q in degrees."""
        M = len(self.kinds)
        q = x.reshape(M, -1)
        n = q.shape[1]
        U = self.blocks(q, self.kinds)
        X = self.X0 + np.einsum("nri,nrj->ij", U, U)
        try:
            K = np.linalg.inv(X)
        except np.linalg.LinAlgError:
            return math.inf, np.zeros_like(x)
        f = float(np.trace(self.W @ K))
        Z = K @ self.W @ K
        # all ± perturbations of every joint of every pose in one batch: (2, M, n) poses
        eye = np.eye(n) * FD_STEP_DEG
        qp = (q[:, None, :] + eye[None]).reshape(-1, n)
        qm = (q[:, None, :] - eye[None]).reshape(-1, n)
        kinds_rep = np.repeat(self.kinds, n)
        Ub = self.blocks(np.vstack([qp, qm]), np.concatenate([kinds_rep, kinds_rep]))
        dU = (Ub[: M * n] - Ub[M * n :]).reshape(M, n, *U.shape[1:]) / (2.0 * FD_STEP_DEG)
        UZ = U @ Z  # (M, r, L)
        grad = -2.0 * np.einsum("mrl,mkrl->mk", UZ, dU)
        return f, grad.ravel()


def refine_poses(
    model: RobotModel,
    q_deg: np.ndarray,
    kinds: np.ndarray,
    parameters: Sequence[str],
    noise: Noise,
    W: np.ndarray,
    prior: np.ndarray | None = None,
    step_deg: float = DEFAULT_STEP_DEG,
    time_limit_s: float | None = None,
) -> Refinement:
    """Locally move the selected poses' joint values to lower (R1); see the module docstring.

    Parameters
    ----------
    model : the robot.
    q_deg : array (M, n), the selected poses' joint values, degrees (within limits).
    kinds : array (M,), their measurement kinds.
    parameters : the L identified parameter names (the columns of W and the prior).
    noise : row noise (whitens the rows, as the selection did).
    W : array (L, L), the work matrix.
    prior : X0 (L, L) of poses already measured (default 0).
    step_deg : largest move of any joint value (> 0, degrees).
    time_limit_s : wall-clock cap (L-BFGS-B stops at its next iteration).
    """
    start = time.perf_counter()
    if not (isinstance(step_deg, int | float) and math.isfinite(step_deg) and step_deg > 0):
        raise SelectionError(f"expected a positive number of degrees, got {step_deg!r}", "step")
    q0 = model.check_q(q_deg, where="selected")
    L = len(parameters)
    X0 = np.zeros((L, L)) if prior is None else np.asarray(prior, dtype=float)
    obj = _Objective(model, np.asarray(kinds), parameters, noise, np.asarray(W, float), X0)
    limits = model.joint_limits_deg()
    lo = np.maximum(q0 - step_deg, limits[:, 0][None]).ravel()
    hi = np.minimum(q0 + step_deg, limits[:, 1][None]).ravel()
    # L-BFGS-B's finite-difference-free interface; stop at the time limit through a callback
    deadline = math.inf if time_limit_s is None else start + time_limit_s

    class _Stop(Exception):
        pass

    before = obj.value(q0.ravel())
    best_x, best_f = q0.ravel().copy(), before

    def fun(x: np.ndarray) -> tuple[float, np.ndarray]:
        nonlocal best_x, best_f
        f, g = obj.value_grad(x)
        if f < best_f:
            best_x, best_f = x.copy(), f
        return f / before, g / before  # relative to the start: scale-free tolerances

    def callback(_: np.ndarray) -> None:
        if time.perf_counter() >= deadline:
            raise _Stop

    status: Status = "converged"
    message, iterations = "", 0
    try:
        res = scipy.optimize.minimize(
            fun,
            q0.ravel(),
            jac=True,
            method="L-BFGS-B",
            bounds=list(zip(lo, hi, strict=True)),
            callback=callback,
            options={"maxiter": MAX_ITER, "ftol": 1e-10, "gtol": 1e-9},
        )
        iterations = int(res.nit)
        message = str(res.message)
        if not res.success:
            status = "iteration_limit" if res.nit >= MAX_ITER else "converged"
    except _Stop:
        status, message = "time_limit", "stopped at the time limit"
    x = np.clip(best_x, lo, hi)
    after = obj.value(x)
    if not after <= before:  # never return a worse design
        x, after = q0.ravel().copy(), before
    return Refinement(
        q_deg=x.reshape(q0.shape),
        variance_before_mm2=before,
        variance_after_mm2=after,
        gain=1.0 - math.sqrt(after / before) if before > 0 else 0.0,
        status=status,
        message=message,
        iterations=iterations,
        elapsed_s=time.perf_counter() - start,
    )
