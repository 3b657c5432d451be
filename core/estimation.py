"""Estimation of the geometric parameters from measured TCP data (calibration steps 3).

The estimate minimizes the whitened residuals ``r_w = diag(1/σ) (f(θ) − y)`` over the identified
parameters θ by nonlinear least squares (``scipy.optimize.least_squares``). Its Jacobian is the
analytic error-propagation matrix of the seed's equations (4)–(6) (:mod:`core.jacobian`)
evaluated at the current estimate, so the model is re-linearized at every iteration.

Residual rows follow ``core.measurements.row_layout``: position rows ``p_model − p_measured``
(mm); orientation rows (kind ``pose``) ``δφ`` with ``R_model ≈ (I + [δφ]×) R_measured``
(:func:`core.frames.rotation_error_rad`), whose derivative is the δφ block of E.

Parameter set: by default every geometric parameter the measurements identify
(:func:`core.identifiability.identify`, preference for parameters near the tool). A model's
nominal values can hide parameters that the real robot exposes (parallel axes at nominal, a TCP
on the last axis), so after each fit the identifiability is checked again at the estimate and the
fit is repeated while the identified set grows.

Statistics (Gauss–Markov at the solution): ``C = s² (J_wᵀ J_w)⁻¹`` with J_w the whitened E at
the estimate and s = 1 when the noise is given (σ known), otherwise the residual estimate
``s² = Σ r_w² / (m − L)``. Under a robust loss, s is the normalized MAD of the whitened
residuals and the flagged outliers are left out of J_w.

Robust losses (``huber``, ``cauchy``): ``least_squares(method="trf", loss=...)`` with
``f_scale = c · s`` (c = 1.345 for Huber, 2.385 for Cauchy: 95 % efficiency under Gaussian
noise). A redescending loss started at the plain solution, where every residual is many σ, can
stall, so the fit is graduated: Cauchy fits from the plain solution with s starting at the
normalized MAD of the residuals and shrinking (re-estimated after each fit) to 1 (σ known) or to
the inliers' MAD (σ unknown); ``huber`` then fits once from the Cauchy solution. A measurement
is flagged as an outlier when its whitened residual, squared and summed over its k rows, exceeds
``s² · χ²_k(0.9973)`` (the 3σ rule for one row).
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.optimize
import scipy.stats

from core.blas import single_threaded_blas
from core.chain import compile_chain
from core.frames import matrix_from_rpy_rad, rotation_error_rad
from core.identifiability import DEFAULT_RTOL, Dependency, Identifiability, identify
from core.jacobian import error_propagation
from core.kinematics import walk_chain
from core.measurement_set import MeasurementError, MeasurementSet
from core.measurements import Noise, row_layout
from core.observability import predicted_rms_mm
from core.robot import ANGLE_FIELDS, ModelError, RobotModel

__all__ = [
    "ROBUST_LOSSES",
    "CalibrationResult",
    "EstimationError",
    "MeasurementSet",
    "ParameterEstimate",
    "calibrate",
    "measurement_residuals",
    "predicted_tcp_rms_mm",
]

ROBUST_LOSSES = ("none", "huber", "cauchy")
#: The default loss: Cauchy, f_scale = 2.385 σ (σ the given noise, or the inliers' MAD): as
#: efficient as least squares (95 %) on clean data, and a few gross errors (a mis-read jig, a
#: tracker beam break) are flagged instead of pulling the fit. ``"none"`` asks for plain least
#: squares.
DEFAULT_ROBUST = "cauchy"
#: f_scale in units of the noise σ: 95 % asymptotic efficiency under Gaussian noise.
ROBUST_SCALE = {"huber": 1.345, "cauchy": 2.385}
#: Probability of the χ²_k quantile used to flag an outlier (3σ for one row).
OUTLIER_PROBABILITY = 0.9973
#: Re-fits allowed while the identified set grows.
MAX_REFITS = 4
#: Cauchy fits allowed while the robust scale shrinks to the noise level.
MAX_ANNEALING = 8
_MAD_TO_SIGMA = 1.4826


class EstimationError(ValueError):
    """A caller mistake (parameters the measurements cannot identify, too few measurements,
    measurements that do not fit the model); the message names the field."""


@dataclass(frozen=True)
class ParameterEstimate:
    """One estimated parameter, in interface units (mm, or degrees for angles)."""

    name: str
    nominal: float
    estimate: float
    std: float


@dataclass(frozen=True)
class CalibrationResult:
    """The calibrated model and how it was reached.

    Attributes
    ----------
    model : the calibrated robot, same convention, joints, limits and name as the input.
    estimates : per estimated parameter, nominal / estimate / standard error (mm or degrees).
    parameters : the estimated parameter names, in column order of ``correlation``.
    unidentifiable : every model parameter these measurements cannot identify (at the estimate);
        they keep their nominal values.
    dependencies : for each unidentifiable name, the identified combination it moves with.
    correlation : array (L, L), correlation of the estimates.
    covariance : array (L, L), covariance in internal units (mm, rad).
    residuals_before, residuals_after : arrays (N,), per measurement the norm of its position
        residual (mm) with the nominal and the calibrated model. For ``pose`` measurements only
        the position part counts here; the orientation part is in ``orientation_*_deg``.
    orientation_before_deg, orientation_after_deg : arrays (N,), the rotation angle between
        measured and model orientation (degrees) for ``pose`` measurements, NaN for the others.
    rms_before_mm, rms_after_mm, max_before_mm, max_after_mm : over ``residuals_*`` (all
        measurements, outliers included).
    rms_after_inliers_mm : RMS over the measurements not flagged as outliers.
    validation_rms_mm, validation_rms_before_mm : the same RMS on held-out measurements with the
        calibrated and the nominal model, or None.
    outliers : indices of the measurements flagged under a robust loss (module docstring).
    sigma_scale : s, the noise scale used for the statistics (1 when the noise σ was given).
    reduced_chi2 : ``Σ r_w² / (m − L)`` over the inliers (≈ 1 when the model and σ are right).
    iterations : Jacobian evaluations summed over all fits.
    converged : every fit met a tolerance of ``least_squares``.
    status : ``"converged"`` or ``"max_iterations"``.
    message : what happened, in words.
    elapsed_s : wall time, seconds.
    warnings : anything a user should know (e.g. the identified set grew at the estimate).
    """

    model: RobotModel
    estimates: tuple[ParameterEstimate, ...]
    parameters: tuple[str, ...]
    unidentifiable: tuple[str, ...]
    dependencies: tuple[Dependency, ...]
    correlation: np.ndarray
    covariance: np.ndarray
    residuals_before: np.ndarray
    residuals_after: np.ndarray
    orientation_before_deg: np.ndarray
    orientation_after_deg: np.ndarray
    rms_before_mm: float
    rms_after_mm: float
    max_before_mm: float
    max_after_mm: float
    rms_after_inliers_mm: float
    validation_rms_mm: float | None
    validation_rms_before_mm: float | None
    outliers: tuple[int, ...]
    sigma_scale: float
    reduced_chi2: float
    iterations: int
    converged: bool
    status: str
    message: str
    elapsed_s: float
    warnings: tuple[str, ...]


class _Problem:
    """Residuals and Jacobian of one measurement set against one model family."""

    def __init__(self, nominal: RobotModel, meas: MeasurementSet, noise: Noise) -> None:
        self.nominal = nominal
        self.noise = noise
        self.q_deg = meas.q_deg
        self.q_rad = np.radians(meas.q_deg)
        self.kinds = meas.kinds
        self.chain = compile_chain(nominal)
        self.index = self.chain.index_of()
        self.values0 = nominal.parameter_vector(self.chain.names)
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

    def raw_residuals(self, model: RobotModel) -> np.ndarray:
        """Unwhitened residual rows (mm, rad) of ``model``, shape (m,)."""
        values = model.parameter_vector(self.chain.names)
        return self._raw(values)

    def _raw(self, values: np.ndarray) -> np.ndarray:
        walk = walk_chain(self.chain, values, self.q_rad)
        out = np.empty(self.n_rows)
        out[self.pos_rows] = walk.origin[self.pos_comp, self.pos_pose] - self.pos_value
        if self.ori_rows.size:
            r_model = walk.axes[:, :, self.pose_idx].transpose(2, 1, 0)
            dphi = rotation_error_rad(r_model, self.r_meas)
            out[self.ori_rows] = dphi[self.ori_slot, self.ori_comp]
        return out

    def values_for(self, names: Sequence[str], theta: np.ndarray, base: np.ndarray) -> np.ndarray:
        values = base.copy()
        values[[self.index[n] for n in names]] = theta
        return values

    def model_for(self, values: np.ndarray) -> RobotModel:
        return self.nominal.with_parameters(self.chain.names, values)

    def whitened_jacobian(self, model: RobotModel, names: Sequence[str]) -> np.ndarray:
        """``E_w`` (m, L) at ``model``."""
        return error_propagation(model, self.q_deg, self.kinds, list(names), self.noise).E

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
class _Fit:
    theta: np.ndarray
    iterations: int
    converged: bool
    message: str


def _least_squares(
    prob: _Problem,
    names: list[str],
    theta0: np.ndarray,
    base: np.ndarray,
    loss: str,
    f_scale: float,
    max_iterations: int,
    rows: np.ndarray | None = None,
) -> _Fit:
    """One nonlinear least-squares fit over ``names`` (internal units), other values ``base``."""

    def fun(theta: np.ndarray) -> np.ndarray:
        r = prob._raw(prob.values_for(names, theta, base)) / prob.sigma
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
    return _Fit(res.x, njev, bool(res.status > 0), str(res.message))


def _mad_scale(r_w: np.ndarray, dof_factor: float) -> float:
    mad = float(np.median(np.abs(r_w - np.median(r_w))))
    return max(_MAD_TO_SIGMA * mad * dof_factor, 1e-12)


def _check_inputs(
    nominal: RobotModel,
    measurements: MeasurementSet,
    robust: str,
    max_iterations: int,
    where: str = "measurements",
) -> None:
    if not isinstance(measurements, MeasurementSet):
        raise EstimationError(f"{where}: expected a MeasurementSet")
    try:
        nominal.check_q(measurements.q_deg, where=f"{where}.q")
    except ModelError as exc:
        raise EstimationError(str(exc)) from None
    if robust not in ROBUST_LOSSES:
        raise EstimationError(f"robust: expected one of {list(ROBUST_LOSSES)}, got {robust!r}")
    if (
        isinstance(max_iterations, bool)
        or int(max_iterations) != max_iterations
        or max_iterations < 1
    ):
        raise EstimationError(
            f"max_iterations: expected a positive integer, got {max_iterations!r}"
        )


def _format_dependency(dep: Dependency) -> str:
    if not dep.combination:
        return f"{dep.name} has no effect on these measurements"
    terms = " + ".join(
        f"{c:.3g}·{n}" for n, c in zip(dep.combination, dep.coefficients, strict=True)
    )
    return f"{dep.name} moves with {terms}"


def _choose_parameters(
    prob: _Problem, model: RobotModel, parameters: Sequence[str] | None
) -> tuple[list[str], bool]:
    """The parameter set at ``model`` and whether the caller fixed it."""
    if parameters is None:
        names = model.parameter_names()
        ident = identify(prob.whitened_jacobian(model, names), names)
        if ident.rank == 0:
            raise EstimationError("measurements: these measurements identify no parameter")
        if ident.rank >= prob.n_rows:
            raise EstimationError(
                f"measurements: {len(prob.kinds)} measurements give {prob.n_rows} rows, no more "
                f"than the {ident.rank} parameters they would identify: the rows, not the poses, "
                "limit what is identified; add measurements (or give fewer 'parameters')"
            )
        return list(ident.identifiable), False
    try:
        names = model.check_parameter_names(parameters)
    except ModelError as exc:
        raise EstimationError(str(exc)) from None
    if not names:
        raise EstimationError("parameters: expected at least one parameter name")
    if prob.n_rows < len(names):
        raise EstimationError(
            f"measurements: {len(prob.kinds)} measurements give {prob.n_rows} rows, fewer than "
            f"the {len(names)} parameters to estimate"
        )
    ident = identify(prob.whitened_jacobian(model, names), names)
    if ident.dependent:
        why = "; ".join(_format_dependency(d) for d in ident.dependent)
        raise EstimationError(
            f"parameters: {list(ident.unidentifiable)} cannot be identified from these "
            f"measurements together with the others ({why}); drop them, or omit 'parameters' to "
            "use the identifiable set"
        )
    return names, True


def _grown(
    prob: _Problem, model: RobotModel, names: list[str], ident: Identifiability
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


def _dependencies(
    prob: _Problem, model: RobotModel, names: list[str], rtol: float = DEFAULT_RTOL
) -> tuple[tuple[Dependency, ...], list[str]]:
    """For every parameter not in ``names``: is its column (at ``model``) in the span of the
    estimated ones (the rule of :func:`identify`: unit columns, residual ≤ rtol)? Returns the
    dependent ones with their combinations, and the names of the others (held, not dependent)."""
    all_names = model.parameter_names()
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
    prob = _Problem(model, measurements, Noise())
    return prob.per_measurement(prob.raw_residuals(model))


def _rms(x: np.ndarray) -> float:
    return float(math.sqrt(float(np.mean(x**2)))) if x.size else 0.0


def calibrate(
    nominal: RobotModel,
    measurements: MeasurementSet,
    parameters: Sequence[str] | None = None,
    noise: Noise | None = None,
    robust: str = DEFAULT_ROBUST,
    validation: MeasurementSet | None = None,
    max_iterations: int = 100,
) -> CalibrationResult:
    """Estimate the geometric parameters from measurements (module docstring for the method).

    Parameters
    ----------
    nominal : the nominal model (start point; unidentifiable parameters keep its values).
    measurements : N measurements, joint readings (N, n) in degrees.
    parameters : names to estimate; default: every parameter these measurements identify,
        ``base.*`` included (a tracker measuring in its own frame).
    noise : σ per position coordinate (mm) and orientation axis (degrees): row weights, and the
        known σ of the statistics. Default: ``Noise()`` weights (1 mm ≙ 1°) and σ estimated
        from the residuals.
    robust : ``"cauchy"`` (default, :data:`DEFAULT_ROBUST`), ``"huber"`` or ``"none"``
        (plain least squares).
    validation : held-out measurements for ``validation_rms_mm``.
    max_iterations : residual evaluations allowed per fit.

    Returns
    -------
    CalibrationResult

    Raises
    ------
    EstimationError for caller mistakes, naming the field.
    """
    with single_threaded_blas():  # small dense problems: BLAS threads only contend
        return _calibrate(
            nominal, measurements, parameters, noise, robust, validation, max_iterations
        )


def _calibrate(
    nominal: RobotModel,
    measurements: MeasurementSet,
    parameters: Sequence[str] | None,
    noise: Noise | None,
    robust: str,
    validation: MeasurementSet | None,
    max_iterations: int,
) -> CalibrationResult:
    start = time.perf_counter()
    _check_inputs(nominal, measurements, robust, max_iterations)
    if validation is not None:
        _check_inputs(nominal, validation, robust, max_iterations, where="validation")
    sigma_known = noise is not None
    weights = noise if noise is not None else Noise()
    prob = _Problem(nominal, measurements, weights)
    warnings: list[str] = []

    names, fixed = _choose_parameters(prob, nominal, parameters)
    base = prob.values0.copy()
    theta = base[[prob.index[n] for n in names]]
    iterations = 0
    converged = True
    messages: list[str] = []
    model = nominal
    for refit in range(MAX_REFITS + 1):
        fit = _least_squares(prob, names, theta, base, "linear", 1.0, max_iterations)
        iterations += fit.iterations
        converged &= fit.converged
        messages.append(fit.message)
        base = prob.values_for(names, fit.theta, base)
        model = prob.model_for(base)
        if fixed:
            break
        all_names = model.parameter_names()
        ident = identify(prob.whitened_jacobian(model, all_names), all_names)
        if ident.rank <= len(names) or refit == MAX_REFITS:
            break
        grown = _grown(prob, model, names, ident)
        if not grown:
            break
        warnings.append(
            f"the measurements identify {ident.rank} parameters at the estimate but {len(names)} "
            f"at the start; re-fitted with {grown} added"
        )
        names = names + grown
        theta = base[[prob.index[n] for n in names]]

    n_rows = prob.n_rows
    dof = n_rows - len(names)
    dof_factor = math.sqrt(n_rows / dof) if dof > 0 else 1.0
    inliers_rows = np.arange(n_rows)
    outliers: tuple[int, ...] = ()
    raw = prob._raw(base)
    if robust != "none":
        # Graduated non-convexity: Cauchy fits with a scale that starts at the (normalized MAD)
        # spread of the plain residuals, which carry the gross errors smeared over every row,
        # and shrinks to the noise σ (σ known) or to the MAD of the inliers (σ unknown). This
        # finds the inliers; a Huber fit then starts next to its own optimum.
        scale = max(_mad_scale(raw / prob.sigma, dof_factor), 1.0 if sigma_known else 0.0)
        for _ in range(MAX_ANNEALING):
            theta = base[[prob.index[n] for n in names]]
            fit = _least_squares(
                prob,
                names,
                theta,
                base,
                "cauchy",
                ROBUST_SCALE["cauchy"] * scale,
                max_iterations,
            )
            iterations += fit.iterations
            converged &= fit.converged
            messages.append(fit.message)
            base = prob.values_for(names, fit.theta, base)
            raw = prob._raw(base)
            new_scale = _mad_scale(raw / prob.sigma, dof_factor)
            if sigma_known:
                new_scale = max(new_scale, 1.0)
            if abs(new_scale - scale) <= 0.05 * scale:
                break
            scale = new_scale
        if sigma_known:
            scale = 1.0
        if robust == "huber":
            theta = base[[prob.index[n] for n in names]]
            fit = _least_squares(
                prob, names, theta, base, "huber", ROBUST_SCALE["huber"] * scale, max_iterations
            )
            iterations += fit.iterations
            converged &= fit.converged
            messages.append(fit.message)
            base = prob.values_for(names, fit.theta, base)
            raw = prob._raw(base)
            if not sigma_known:
                scale = _mad_scale(raw / prob.sigma, dof_factor)
        model = prob.model_for(base)
        chi2 = prob.chi2_per_measurement(raw)
        k = np.bincount(prob.row_pose, minlength=len(prob.kinds))
        limit = scale**2 * scipy.stats.chi2.ppf(OUTLIER_PROBABILITY, k)
        flagged = np.flatnonzero(chi2 > limit)
        outliers = tuple(int(i) for i in flagged)
        inliers_rows = np.flatnonzero(~np.isin(prob.row_pose, flagged))

    # Statistics at the solution.
    e_w = prob.whitened_jacobian(model, names)[inliers_rows]
    r_w = (raw / prob.sigma)[inliers_rows]
    dof_in = inliers_rows.size - len(names)
    reduced_chi2 = float(np.sum(r_w**2) / dof_in) if dof_in > 0 else math.nan
    if sigma_known:
        s2 = 1.0
        if dof_in > 0 and reduced_chi2 > 4.0:
            warnings.append(
                f"the residuals are {math.sqrt(reduced_chi2):.3g}× the given noise σ: the model "
                "or the noise figure is wrong (standard errors assume the given σ)"
            )
    elif robust != "none":
        s2 = scale**2
    elif dof_in > 0:
        s2 = reduced_chi2
    else:
        s2 = math.nan
        warnings.append(
            "as many rows as parameters and no noise given: standard errors cannot be estimated"
        )
    _, sv, vt = np.linalg.svd(e_w, full_matrices=False)
    if sv.size < len(names) or sv.min() <= sv.max() * 1e-12:
        warnings.append(
            "the parameters are not identifiable at the solution (EᵀE singular): standard "
            "errors and correlations are undefined (NaN)"
        )
        cov = np.full((len(names), len(names)), np.nan)
    else:
        cov = s2 * (vt.T / sv**2) @ vt
    std = np.sqrt(np.maximum(np.diag(cov), 0.0))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(std, std)
    np.fill_diagonal(corr, 1.0)

    estimates = []
    nominal_vec = nominal.parameter_vector(names)
    est_vec = model.parameter_vector(names)
    for i, name in enumerate(names):
        to_shown = math.degrees if name.split(".", 1)[1] in ANGLE_FIELDS else float
        estimates.append(
            ParameterEstimate(
                name, to_shown(nominal_vec[i]), to_shown(est_vec[i]), to_shown(std[i])
            )
        )

    deps, held = _dependencies(prob, model, names)
    unident = tuple(d.name for d in deps)
    if held:  # only possible with an explicit list
        warnings.append(f"identifiable but held at nominal (not in 'parameters'): {held}")

    before_pos, before_ori = prob.per_measurement(prob._raw(prob.values0))
    after_pos, after_ori = prob.per_measurement(raw)
    inlier_mask = np.ones(len(prob.kinds), dtype=bool)
    inlier_mask[list(outliers)] = False

    val_rms = val_before = None
    if validation is not None:
        vp = _Problem(nominal, validation, weights)
        val_rms = _rms(vp.per_measurement(vp._raw(base))[0])
        val_before = _rms(vp.per_measurement(vp._raw(vp.values0))[0])
    if robust == "none":
        big = prob.chi2_per_measurement(raw) / (s2 if math.isfinite(s2) and s2 > 0 else 1.0)
        k = np.bincount(prob.row_pose, minlength=len(prob.kinds))
        n_big = int(np.sum(big > scipy.stats.chi2.ppf(OUTLIER_PROBABILITY, k)))
        if n_big:
            warnings.append(
                f"{n_big} measurement(s) lie beyond 3σ of the fit; robust='cauchy' (the default)"
                " flags gross errors instead of fitting them"
            )
    status = "converged" if converged else "max_iterations"
    message = (
        f"estimated {len(names)} parameters from {len(prob.kinds)} measurements ({n_rows} rows)"
        f" in {len(messages)} fit(s): {messages[-1]}"
    )
    return CalibrationResult(
        model=model,
        estimates=tuple(estimates),
        parameters=tuple(names),
        unidentifiable=unident,
        dependencies=deps,
        correlation=corr,
        covariance=cov,
        residuals_before=before_pos,
        residuals_after=after_pos,
        orientation_before_deg=before_ori,
        orientation_after_deg=after_ori,
        rms_before_mm=_rms(before_pos),
        rms_after_mm=_rms(after_pos),
        max_before_mm=float(before_pos.max()),
        max_after_mm=float(after_pos.max()),
        rms_after_inliers_mm=_rms(after_pos[inlier_mask]),
        validation_rms_mm=val_rms,
        validation_rms_before_mm=val_before,
        outliers=outliers,
        sigma_scale=float(math.sqrt(s2)) if math.isfinite(s2) else math.nan,
        reduced_chi2=reduced_chi2,
        iterations=iterations,
        converged=converged,
        status=status,
        message=message,
        elapsed_s=time.perf_counter() - start,
        warnings=tuple(warnings),
    )


def predicted_tcp_rms_mm(
    model: RobotModel,
    measurements: MeasurementSet | tuple[np.ndarray, np.ndarray],
    parameters: Sequence[str],
    noise: Noise,
    q_eval_deg: np.ndarray,
) -> float:
    """Cramér–Rao prediction of the RMS TCP position error (mm) after calibration
    (CONVENTIONS.md): ``sqrt(mean_j trace(J_j C J_jᵀ))``, ``C = (E_wᵀE_w)⁻¹`` from the measured
    poses (whitened by ``noise``) and J_j the position blocks at ``q_eval_deg`` (P, n), both for
    ``parameters`` at ``model``."""
    if isinstance(measurements, MeasurementSet):
        q, kinds = measurements.q_deg, measurements.kinds
    else:
        q, kinds = measurements
    e_w = error_propagation(model, q, kinds, list(parameters), noise).E
    from core.jacobian import pose_jacobian

    j_eval, _ = pose_jacobian(model, q_eval_deg, list(parameters), orientation=False)
    return predicted_rms_mm(e_w, j_eval)


# Keep MeasurementError importable from here too: the HTTP layer maps both to 422.
__all__ += ["MeasurementError"]
