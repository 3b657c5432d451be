"""The calibration problem of one measurement set: whitened residual rows and their analytic
Jacobian against one model family (:mod:`core.estimation` fits it).

Residual rows follow ``core.measurements.row_layout``: position rows ``p_model − p_measured``
(mm); orientation rows (kind ``pose``) ``δφ`` with ``R_model ≈ (I + [δφ]×) R_measured``
(:func:`core.frames.rotation_error_rad`), whose derivative is the δφ block of E (the seed's
equations (4)–(6), :func:`core.jacobian.stacked_jacobian`). The joint readings, the row layout
and the row σ are checked and computed once, when the problem is built; every residual and
Jacobian evaluation of the fit reuses them.

Joint compliance (core.compliance): when the measurements carry payloads, the parameter vector
holds, after the chain's geometric values, every joint's compliance (rad/(N·m)); the model's
TCP is then ``T(q + c·τ(q))`` with τ the gravity torques of the current geometry, and the
Jacobian's compliance columns are equation (3) of core.compliance.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.optimize

from core.chain import compile_chain
from core.compliance import (
    compliant_stacked_jacobian,
    gravity_torques,
    is_compliance,
    measurement_loads,
)
from core.frames import matrix_from_rpy_rad, rotation_error_rad
from core.identifiability import DEFAULT_RTOL, Dependency, Identifiability, identify
from core.jacobian import stacked_jacobian
from core.kinematics import walk_chain
from core.measurement_set import MeasurementSet
from core.measurements import Noise, row_layout
from core.progress import evaluated
from core.robot import RobotModel

#: Normal-consistency factor of the median absolute deviation (σ = 1.4826 · MAD).
MAD_TO_SIGMA = 1.4826


class CalibrationProblem:
    """Residuals and Jacobian of one measurement set against one model family."""

    def __init__(
        self,
        nominal: RobotModel,
        meas: MeasurementSet,
        noise: Noise,
        compliance: bool = False,
    ) -> None:
        self.nominal = nominal
        self.noise = noise
        self.q_deg = meas.q_deg
        self.q_rad = nominal.q_internal(meas.q_deg)  # rad, or mm for prismatic joints
        self.kinds = meas.kinds
        self.chain = compile_chain(nominal)
        #: compliances are estimated (candidates of the identifiable set)
        self.compliance = compliance
        self.loads = measurement_loads(nominal, meas) if meas.has_payload else None
        self.names = list(self.chain.names)
        self.n_chain = len(self.names)
        if self.loads is not None:
            self.names += nominal.compliance_names()
        self.index = {name: k for k, name in enumerate(self.names)}
        self.values0 = nominal.parameter_vector(self.names)
        # τ of the last parameter values: least squares asks for the residuals and then the
        # Jacobian at the same point, and τ costs two chain walks.
        self._torques: tuple[bytes, np.ndarray] | None = None

        row_pose, row_comp = row_layout(meas.kinds)
        self.row_pose, self.row_comp = row_pose, row_comp
        self.sigma = noise.row_sigma(row_comp)
        self.pos_rows = np.flatnonzero(row_comp < 3)
        one_row = ~np.isin(meas.kinds, ("pose", "position"))
        col = np.where(one_row[row_pose], 0, row_comp)
        self.pos_pose = row_pose[self.pos_rows]
        self.pos_comp = row_comp[self.pos_rows]
        self.pos_value = meas.values[self.pos_pose, col[self.pos_rows]]
        self.ori_rows = np.flatnonzero(row_comp >= 3)
        self.pose_idx = np.flatnonzero(meas.kinds == "pose")
        self.r_meas = matrix_from_rpy_rad(np.radians(meas.values[self.pose_idx, 3:6]))
        # orientation row → position of its pose within pose_idx
        where = np.full(len(meas.kinds), -1)
        where[self.pose_idx] = np.arange(self.pose_idx.size)
        self.ori_slot = where[row_pose[self.ori_rows]]
        self.ori_comp = row_comp[self.ori_rows] - 3
        self.n_rows = row_pose.size

    def torques(self, values: np.ndarray) -> np.ndarray:
        """Gravity torques (N, n) N·m of the model with parameter ``values`` (payloads given)."""
        key = values.tobytes()
        if self._torques is None or self._torques[0] != key:
            if self.loads is None:  # a defect of ours: torques are asked only with payloads
                raise RuntimeError("gravity torques asked of measurements without payloads")
            self._torques = (key, gravity_torques(self.model_for(values), self.q_deg, self.loads))
        return self._torques[1]

    def candidate_names(self, model: RobotModel) -> list[str]:
        """The names the identifiable set is chosen from: geometric, and the compliances when
        they are estimated."""
        names = model.parameter_names()
        return names + model.compliance_names() if self.compliance else names

    def raw_residuals(self, model: RobotModel) -> np.ndarray:
        """Unwhitened residual rows (mm, rad) of ``model``, shape (m,)."""
        values = model.parameter_vector(self.names)
        return self.raw_values(values)

    def raw_values(self, values: np.ndarray) -> np.ndarray:
        q_rad = self.q_rad
        if self.loads is not None and np.any(values[self.n_chain :]):
            # The arm holds q + c·τ(q), τ from the current geometry (core.compliance (1)–(2)).
            q_rad = q_rad + values[self.n_chain :] * self.torques(values)
        walk = walk_chain(self.chain, values[: self.n_chain], q_rad)
        out = np.empty(self.n_rows)
        out[self.pos_rows] = walk.origin[self.pos_comp, self.pos_pose] - self.pos_value
        if self.ori_rows.size:
            r_model = walk.axes[:, :, self.pose_idx].transpose(2, 1, 0)
            dphi = rotation_error_rad(r_model, self.r_meas)
            out[self.ori_rows] = dphi[self.ori_slot, self.ori_comp]
        return out

    _raw = raw_values  # former private name (tests use it)

    def values_for(self, names: Sequence[str], theta: np.ndarray, base: np.ndarray) -> np.ndarray:
        values = base.copy()
        values[[self.index[n] for n in names]] = theta
        return values

    def model_for(self, values: np.ndarray) -> RobotModel:
        return self.nominal.with_parameters(self.names, values)

    def whitened_jacobian(self, model: RobotModel, names: Sequence[str]) -> np.ndarray:
        """``E_w`` (m, L) at ``model`` (``names`` valid; rows whitened by the stored σ); at the
        deflected poses, with compliance columns, when the measurements carry payloads."""
        if self.loads is not None and (
            model.has_compliance or any(is_compliance(n) for n in names)
        ):
            return compliant_stacked_jacobian(
                model,
                self.q_deg,
                model.compliance_rad(),
                self.loads,
                names,
                self.row_pose,
                self.row_comp,
                self.sigma,
                self.torques(model.parameter_vector(self.names)),
            )
        if any(is_compliance(n) for n in names):  # no payload: no torque, no effect
            out = np.zeros((self.n_rows, len(names)), order="F")
            geo = [k for k, n in enumerate(names) if not is_compliance(n)]
            if geo:
                out[:, geo] = self.whitened_jacobian(model, [names[k] for k in geo])
            return out
        e_w, _ = stacked_jacobian(
            model, self.q_deg, list(names), self.row_pose, self.row_comp, self.sigma
        )
        return e_w

    def per_measurement(self, raw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Position residual norm (mm) and orientation angle (deg, NaN if none), each (N,)."""
        n = len(self.kinds)
        pos = np.sqrt(np.bincount(self.pos_pose, weights=raw[self.pos_rows] ** 2, minlength=n))
        ori = np.full(n, np.nan)
        if self.ori_rows.size:
            ang = np.sqrt(
                np.bincount(
                    self.ori_slot, weights=raw[self.ori_rows] ** 2, minlength=len(self.pose_idx)
                )
            )
            ori[self.pose_idx] = np.degrees(ang)
        return pos, ori

    def chi2_per_measurement(self, raw: np.ndarray) -> np.ndarray:
        """Squared whitened residual summed over each measurement's rows, (N,)."""
        return np.bincount(
            self.row_pose, weights=(raw / self.sigma) ** 2, minlength=len(self.kinds)
        )


@dataclass
class Fit:
    """One least-squares fit: the estimate (internal units), Jacobian evaluations, whether a
    tolerance was met, and scipy's message."""

    theta: np.ndarray
    iterations: int
    converged: bool
    message: str


def least_squares_fit(
    prob: CalibrationProblem,
    names: list[str],
    theta0: np.ndarray,
    base: np.ndarray,
    loss: str,
    f_scale: float,
    max_iterations: int,
    rows: np.ndarray | None = None,
) -> Fit:
    """One nonlinear least-squares fit over ``names`` (internal units), other values ``base``."""

    def fun(theta: np.ndarray) -> np.ndarray:
        evaluated()  # progress: one residual evaluation (a no-op outside a reported call)
        r = prob.raw_values(prob.values_for(names, theta, base)) / prob.sigma
        return r if rows is None else r[rows]

    def jac(theta: np.ndarray) -> np.ndarray:
        model = prob.model_for(prob.values_for(names, theta, base))
        e = prob.whitened_jacobian(model, names)
        return e if rows is None else e[rows]

    m = prob.n_rows if rows is None else rows.size
    method = "lm" if loss == "linear" and m >= len(names) else "trf"
    res = scipy.optimize.least_squares(
        fun,
        theta0,
        jac=jac,
        method=method,
        loss=loss,
        f_scale=f_scale,
        x_scale="jac",
        max_nfev=max_iterations,
    )
    if res.status < 0:  # improper input: a bug of ours, not the caller's
        raise RuntimeError(f"least_squares failed: {res.message}")
    njev = int(res.njev) if res.njev is not None else int(res.nfev)
    return Fit(res.x, njev, bool(res.status > 0), str(res.message))


def mad_scale(r_w: np.ndarray, dof_factor: float) -> float:
    mad = float(np.median(np.abs(r_w - np.median(r_w))))
    return max(MAD_TO_SIGMA * mad * dof_factor, 1e-12)


def grown_parameters(
    prob: CalibrationProblem, model: RobotModel, names: list[str], ident: Identifiability
) -> list[str]:
    """Parameters identifiable at ``model`` that add a direction to the columns of ``names``
    (tried in the check's order; rank by the same rule as :func:`identify`), so that the
    parameters already estimated stay estimated."""
    candidates = [n for n in ident.identifiable if n not in names]
    cols = names + candidates
    e = prob.whitened_jacobian(model, cols)
    kept = list(range(len(names)))
    rank = identify(e[:, kept], names, ident.rtol).rank
    added = []
    for j in range(len(names), len(cols)):
        trial = identify(e[:, kept + [j]], [cols[i] for i in kept + [j]], ident.rtol).rank
        if trial > rank:
            kept.append(j)
            rank = trial
            added.append(cols[j])
    return added


def dependencies_at(
    prob: CalibrationProblem, model: RobotModel, names: list[str], rtol: float = DEFAULT_RTOL
) -> tuple[tuple[Dependency, ...], list[str]]:
    """For every parameter not in ``names``: is its column (at ``model``) in the span of the
    estimated ones (the rule of :func:`identify`: unit columns, residual ≤ rtol)? Returns the
    dependent ones with their combinations, and the names of the others (held, not dependent)."""
    all_names = prob.candidate_names(model)
    others = [n for n in all_names if n not in set(names)]
    if not others:
        return (), []
    e = prob.whitened_jacobian(model, names + others)
    norms = np.linalg.norm(e, axis=0)
    norms = np.where(norms > rtol * norms.max(initial=0.0), norms, 0.0)
    unit = e / np.where(norms > 0, norms, 1.0)
    k = len(names)
    coef, *_ = np.linalg.lstsq(unit[:, :k], unit[:, k:], rcond=None)
    resid = np.linalg.norm(unit[:, k:] - unit[:, :k] @ coef, axis=0)
    deps, held = [], []
    for j, name in enumerate(others):
        if norms[k + j] == 0.0:
            deps.append(Dependency(name, (), ()))
        elif resid[j] <= rtol:
            c = coef[:, j]
            big = np.flatnonzero(np.abs(c) > 1e-6)
            deps.append(
                Dependency(
                    name,
                    tuple(names[b] for b in big),
                    tuple(float(c[b] * norms[k + j] / norms[b]) for b in big),
                )
            )
        else:
            held.append(name)
    return tuple(deps), held


def measurement_residuals(
    model: RobotModel, measurements: MeasurementSet
) -> tuple[np.ndarray, np.ndarray]:
    """Per measurement: position residual norm (mm) and orientation error angle (degrees, NaN
    for kinds without orientation) of ``model``; each shape (N,)."""
    prob = CalibrationProblem(model, measurements, Noise())
    return prob.per_measurement(prob.raw_residuals(model))


def rms(x: np.ndarray) -> float:
    return float(math.sqrt(float(np.mean(x**2)))) if x.size else 0.0
