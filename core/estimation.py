"""Estimation of the geometric parameters from measured TCP data (calibration steps 3).

The estimate minimizes the whitened residuals ``r_w = diag(1/σ) (f(θ) − y)`` over the identified
parameters θ by nonlinear least squares (``scipy.optimize.least_squares``). Its Jacobian is the
analytic error-propagation matrix of the seed's equations (4)–(6) (:mod:`core.jacobian`)
evaluated at the current estimate, so the model is re-linearized at every iteration.

Residual rows follow ``core.measurements.row_layout``: position rows ``p_model − p_measured``
(mm); orientation rows (kind ``pose``) ``δφ`` with ``R_model ≈ (I + [δφ]×) R_measured``
(:func:`core.frames.rotation_error_rad`), whose derivative is the δφ block of E.

Parameter set: by default every geometric parameter the measurements identify at nominal
(:func:`core.identifiability.identify`, preference for parameters near the tool). A model's
nominal values can hide parameters that the real robot exposes (parallel axes at nominal, a TCP
on the last axis), so after the fit the identifiability is checked again at the estimate; the
newly identifiable parameters are added only when an information criterion (BIC by default)
says the model improves and the re-fit converges (:mod:`core.model_selection`), so a parameter
that the data barely determine is not estimated and growth never ends unconverged.

Every result carries a verdict, the misconfiguration findings and held-out figures
(:mod:`core.assessment`) unless ``assess=False``.

Joint compliance (``compliance=True``, core.compliance): the measurements carry payloads; the
identifiable ``j{i}.compliance`` join the parameter vector (rad/(N·m) inside, µrad/(N·m) in the
estimates), the residuals use the deflected TCP ``T(q + c·τ(q))`` and the Jacobian the
compliance columns. A model that already has compliances is deflected whether or not they are
estimated.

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
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
import scipy.optimize
import scipy.stats

from core.assessment import with_assessment
from core.blas import single_threaded_blas
from core.calibration_problem import (
    CalibrationProblem,
    dependencies_at,
    least_squares_fit,
    mad_scale,
    measurement_residuals,
    rms,
)
from core.calibration_result import CalibrationResult, ParameterEstimate
from core.compliance import (
    compliance_names,
    is_compliance,
)
from core.errors import EstimationError
from core.identifiability import Dependency, identify
from core.measurement_set import MeasurementError, MeasurementSet
from core.measurements import Noise
from core.model_selection import Criterion, ModelSelection, select_for_problem
from core.prediction import predicted_tcp_rms_mm
from core.progress import ProgressCallback, Reporter, check_progress, enter_phase, reporting
from core.robot import ANGLE_FIELDS, RAD_PER_MICRORAD, ModelError, RobotModel
from core.validation import ValidationSource, holdout_split
from core.vocabulary import ROBUST_LOSSES, RobustLoss, Status

__all__ = [
    "ROBUST_LOSSES",
    "CalibrationResult",
    "EstimationError",
    "MeasurementError",
    "MeasurementSet",
    "ParameterEstimate",
    "calibrate",
    "measurement_residuals",
    "predicted_tcp_rms_mm",
]

#: The service's default loss (``/v1/calibrations``, the CSV upload): Cauchy, f_scale = 2.385 σ
#: (σ the given noise, or the inliers' MAD): as efficient as least squares (95 %) on clean data,
#: and a few gross errors (a mis-read jig, a tracker beam break) are flagged instead of pulling
#: the fit. :func:`calibrate` itself defaults to plain least squares, which the study, the
#: Cramér–Rao checks and the verdict's detectors are built on.
DEFAULT_ROBUST: RobustLoss = "cauchy"
#: f_scale in units of the noise σ: 95 % asymptotic efficiency under Gaussian noise.
ROBUST_SCALE = {"huber": 1.345, "cauchy": 2.385}
#: Probability of the χ²_k quantile used to flag an outlier (3σ for one row).
OUTLIER_PROBABILITY = 0.9973
#: Cauchy fits allowed while the robust scale shrinks to the noise level.
MAX_ANNEALING = 8


def _check_measurements(nominal: RobotModel, measurements: object, where: str) -> None:
    if not isinstance(measurements, MeasurementSet):
        raise EstimationError("expected a MeasurementSet", field=where)
    try:
        nominal.check_q(measurements.q_deg, where=f"{where}.q")
    except ModelError as exc:
        raise EstimationError(exc.message, field=exc.field) from None


def _check_inputs(
    nominal: RobotModel,
    measurements: MeasurementSet,
    validation: MeasurementSet | None,
    robust: str,
    max_iterations: int,
    compliance: bool = False,
) -> None:
    """Every input of :func:`calibrate` checked once (the fit's inner loops trust them)."""
    _check_measurements(nominal, measurements, "measurements")
    if not isinstance(compliance, bool):
        raise EstimationError(f"expected true or false, got {compliance!r}", field="compliance")
    if compliance and not compliance_names(nominal):
        raise EstimationError(
            "this robot has no revolute joint: joint compliance is defined for revolute joints",
            field="compliance",
        )
    if compliance and not measurements.has_payload:
        raise EstimationError(
            "no measurement carries a payload (payload_kg > 0): the compliances have no "
            "effect on these measurements; measure some poses under a payload",
            field="compliance",
        )
    if robust not in ROBUST_LOSSES:
        raise EstimationError(
            f"expected one of {list(ROBUST_LOSSES)}, got {robust!r}", field="robust"
        )
    if (
        isinstance(max_iterations, bool)
        or int(max_iterations) != max_iterations
        or max_iterations < 1
    ):
        raise EstimationError(
            f"expected a positive integer, got {max_iterations!r}", field="max_iterations"
        )
    if validation is not None:
        _check_measurements(nominal, validation, "validation")


def _format_dependency(dep: Dependency) -> str:
    if not dep.combination:
        return f"{dep.name} has no effect on these measurements"
    terms = " + ".join(
        f"{c:.3g}·{n}" for n, c in zip(dep.combination, dep.coefficients, strict=True)
    )
    return f"{dep.name} moves with {terms}"


def _choose_parameters(
    prob: CalibrationProblem, model: RobotModel, parameters: Sequence[str] | None
) -> tuple[list[str], bool]:
    """The parameter set at ``model`` and whether the caller fixed it."""
    if parameters is None:
        names = prob.candidate_names(model)
        ident = identify(prob.whitened_jacobian(model, names), names)
        if ident.rank == 0:
            raise EstimationError("these measurements identify no parameter", field="measurements")
        if ident.rank >= prob.n_rows:
            raise EstimationError(
                f"{len(prob.kinds)} measurements give {prob.n_rows} rows, no more "
                f"than the {ident.rank} parameters they would identify: the rows, not the poses, "
                "limit what is identified; add measurements (or give fewer 'parameters')",
                field="measurements",
            )
        return list(ident.identifiable), False
    try:
        names = model.check_parameter_names(parameters, compliance=prob.loads is not None)
    except ModelError as exc:
        raise EstimationError(exc.message, field=exc.field) from None
    if not names:
        raise EstimationError("expected at least one parameter name", field="parameters")
    if prob.compliance and not any(is_compliance(n) for n in names):
        # compliance=True adds the compliances these measurements identify beside the list
        extra = [n for n in model.compliance_names() if n not in names]
        ident = identify(prob.whitened_jacobian(model, names + extra), names + extra)
        names = names + [n for n in extra if n in ident.identifiable]
    if prob.n_rows < len(names):
        raise EstimationError(
            f"{len(prob.kinds)} measurements give {prob.n_rows} rows, fewer than "
            f"the {len(names)} parameters to estimate",
            field="measurements",
        )
    ident = identify(prob.whitened_jacobian(model, names), names)
    if ident.dependent:
        why = "; ".join(_format_dependency(d) for d in ident.dependent)
        raise EstimationError(
            f"{list(ident.unidentifiable)} cannot be identified from these "
            f"measurements together with the others ({why}); drop them, or omit 'parameters' to "
            "use the identifiable set",
            field="parameters",
        )
    return names, True


def calibrate(
    nominal: RobotModel,
    measurements: MeasurementSet,
    parameters: Sequence[str] | None = None,
    noise: Noise | None = None,
    robust: str = "none",
    validation: MeasurementSet | None = None,
    max_iterations: int = 100,
    criterion: Criterion = "bic",
    drop: bool = False,
    holdout: float | None = None,
    folds: int | None = None,
    seed: int = 0,
    assess: bool = True,
    compliance: bool = False,
    progress: ProgressCallback | None = None,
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
    robust : ``"none"`` (plain least squares, the default here), ``"huber"`` or ``"cauchy"``
        (:data:`DEFAULT_ROBUST`, the service's default).
    validation : held-out measurements for ``validation_rms_mm``.
    max_iterations : residual evaluations allowed per fit.
    criterion : ``"bic"``, ``"aic"`` or ``"rank"``: what decides changes of the default
        parameter set (:mod:`core.model_selection`).
    drop : also drop parameters the criterion finds not worth estimating (default set only).
    holdout : a fraction of ``measurements`` held out (seeded by ``seed``) as validation.
    folds : k of a k-fold cross-validation of the chosen parameter set when no validation
        measurements are given (None: none; the service asks for 5).
    seed : the holdout split and the folds.
    assess : add the verdict, the misconfiguration findings and the validation report
        (:mod:`core.assessment`); False for the fit alone.
    compliance : also estimate the joint compliances ``j{i}.compliance`` the measurements
        identify (they need payloads, ``MeasurementSet.payload_kg``).
    progress : a :class:`core.progress.Progress` callback: the phases ``fit`` (with the model
        selection), ``robust``, ``assessment`` (the folds), ``done``, and the residual
        ``evaluations`` of every fit so far, at most every
        :data:`core.progress.PROGRESS_PERIOD_S` s (``best`` and ``bound`` stay None: the fits
        are on different parameter sets and rows, their costs do not compare).

    Returns
    -------
    CalibrationResult

    Raises
    ------
    EstimationError for caller mistakes, naming the field.
    """
    reporter = Reporter(check_progress(progress))
    with single_threaded_blas(), reporting(reporter):  # BLAS threads only contend here
        result = _calibrate_steps(
            nominal,
            measurements,
            parameters,
            noise,
            robust,
            validation,
            max_iterations,
            criterion,
            drop,
            holdout,
            folds,
            seed,
            assess,
            compliance,
        )
    reporter.phase, reporter.fraction = "done", 1.0
    reporter.emit(iterations=result.iterations)
    return result


def _calibrate_steps(
    nominal: RobotModel,
    measurements: MeasurementSet,
    parameters: Sequence[str] | None,
    noise: Noise | None,
    robust: str,
    validation: MeasurementSet | None,
    max_iterations: int,
    criterion: Criterion,
    drop: bool,
    holdout: float | None,
    folds: int | None,
    seed: int,
    assess: bool,
    compliance: bool,
) -> CalibrationResult:
    """:func:`calibrate` after its progress set-up: holdout, the fit, the assessment."""
    source: ValidationSource = "validation"
    if holdout is not None:
        if validation is not None:
            raise EstimationError(
                "give either 'validation' measurements or a 'holdout' fraction, not both",
                field="holdout",
            )
        _check_measurements(nominal, measurements, "measurements")
        measurements, validation = holdout_split(measurements, holdout, seed)
        source = "holdout"
    result = _calibrate(
        nominal,
        measurements,
        parameters,
        noise,
        robust,
        validation,
        max_iterations,
        criterion,
        drop,
        compliance,
    )
    if not assess:
        return result
    enter_phase("assessment")
    return with_assessment(
        result,
        nominal,
        measurements,
        parameters,
        noise,
        robust,
        validation,
        source,
        folds,
        seed,
        max_iterations,
    )


@dataclass
class _Run:
    """The state one calibration carries from step to step: the current parameter values
    (internal units, every chain parameter), the estimated names, and the bookkeeping."""

    base: np.ndarray
    names: list[str]
    iterations: int = 0
    converged: bool = True
    messages: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    selection: ModelSelection | None = None

    def fit(self, prob: CalibrationProblem, loss: str, f_scale: float, max_iterations: int) -> None:
        """One least-squares fit of ``names`` from the current values; the values move."""
        theta = self.base[[prob.index[n] for n in self.names]]
        fit = least_squares_fit(prob, self.names, theta, self.base, loss, f_scale, max_iterations)
        self.iterations += fit.iterations
        self.converged &= fit.converged
        self.messages.append(fit.message)
        self.base = prob.values_for(self.names, fit.theta, self.base)


@dataclass(frozen=True)
class _RobustFit:
    """What the robust step leaves: residual rows (mm, rad), the robust scale s, the flagged
    measurements and the residual rows of the others."""

    raw: np.ndarray
    scale: float
    outliers: tuple[int, ...]
    inlier_rows: np.ndarray


@dataclass(frozen=True)
class _Statistics:
    """Gauss–Markov statistics at the solution (module docstring)."""

    s2: float
    reduced_chi2: float
    covariance: np.ndarray
    std: np.ndarray
    correlation: np.ndarray


def _fit_and_grow(
    prob: CalibrationProblem,
    run: _Run,
    fixed: bool,
    max_iterations: int,
    sigma_known: bool,
    criterion: Criterion,
    drop: bool,
) -> RobotModel:
    """Plain least squares; unless the parameters were given, the model selection decides
    whether parameters identifiable at the estimate join the set (module docstring)."""
    if fixed:
        run.fit(prob, "linear", 1.0, max_iterations)
        return prob.model_for(run.base)
    selection, fits = select_for_problem(
        prob, run.names, max_iterations, sigma_known, criterion=criterion, drop=drop
    )
    chosen = selection.fit
    run.selection = selection
    run.names = list(chosen.names)
    run.base = chosen.state
    run.iterations += sum(f.iterations for f in fits)
    run.converged = chosen.converged  # rejected trials do not count
    run.messages += [f.message for f in fits[:-1]] + [chosen.message]  # the chosen's last
    grown = [
        n for t in selection.trials[1:] if t.accepted and t.action == "grow" for n in t.changed
    ]
    if grown:
        run.warnings.append(
            "the measurements identify more parameters at the estimate than at the start; "
            f"re-fitted with {grown} added ({criterion.upper()} improved)"
        )
    return prob.model_for(run.base)


def _robust_refit(
    prob: CalibrationProblem,
    run: _Run,
    robust: str,
    sigma_known: bool,
    dof_factor: float,
    max_iterations: int,
) -> _RobustFit:
    """Under a robust loss, the graduated Cauchy fits, the Huber fit and the outlier test
    (module docstring); with ``robust="none"`` the plain solution, nothing flagged."""
    raw = prob.raw_values(run.base)
    if robust == "none":
        return _RobustFit(raw, math.nan, (), np.arange(prob.n_rows))
    # Graduated non-convexity: Cauchy fits with a scale that starts at the (normalized MAD)
    # spread of the plain residuals, which carry the gross errors smeared over every row,
    # and shrinks to the noise σ (σ known) or to the MAD of the inliers (σ unknown). This
    # finds the inliers; a Huber fit then starts next to its own optimum.
    scale = max(mad_scale(raw / prob.sigma, dof_factor), 1.0 if sigma_known else 0.0)
    for _ in range(MAX_ANNEALING):
        run.fit(prob, "cauchy", ROBUST_SCALE["cauchy"] * scale, max_iterations)
        raw = prob.raw_values(run.base)
        new_scale = mad_scale(raw / prob.sigma, dof_factor)
        if sigma_known:
            new_scale = max(new_scale, 1.0)
        if abs(new_scale - scale) <= 0.05 * scale:
            break
        scale = new_scale
    if sigma_known:
        scale = 1.0
    if robust == "huber":
        run.fit(prob, "huber", ROBUST_SCALE["huber"] * scale, max_iterations)
        raw = prob.raw_values(run.base)
        if not sigma_known:
            scale = mad_scale(raw / prob.sigma, dof_factor)
    chi2 = prob.chi2_per_measurement(raw)
    k = np.bincount(prob.row_pose, minlength=len(prob.kinds))
    limit = scale**2 * scipy.stats.chi2.ppf(OUTLIER_PROBABILITY, k)
    flagged = np.flatnonzero(chi2 > limit)
    inlier_rows = np.flatnonzero(~np.isin(prob.row_pose, flagged))
    return _RobustFit(raw, scale, tuple(int(i) for i in flagged), inlier_rows)


def _statistics(
    prob: CalibrationProblem,
    model: RobotModel,
    run: _Run,
    robust_fit: _RobustFit,
    robust: str,
    sigma_known: bool,
) -> _Statistics:
    """``C = s² (J_wᵀ J_w)⁻¹`` over the inlier rows, with s per the module docstring."""
    names, rows = run.names, robust_fit.inlier_rows
    e_w = prob.whitened_jacobian(model, names)[rows]
    r_w = (robust_fit.raw / prob.sigma)[rows]
    dof_in = rows.size - len(names)
    reduced_chi2 = float(np.sum(r_w**2) / dof_in) if dof_in > 0 else math.nan
    if sigma_known:
        s2 = 1.0
        if dof_in > 0 and reduced_chi2 > 4.0:
            run.warnings.append(
                f"the residuals are {math.sqrt(reduced_chi2):.3g}× the given noise σ: the model "
                "or the noise figure is wrong (standard errors assume the given σ)"
            )
    elif robust != "none":
        s2 = robust_fit.scale**2
    elif dof_in > 0:
        s2 = reduced_chi2
    else:
        s2 = math.nan
        run.warnings.append(
            "as many rows as parameters and no noise given: standard errors cannot be estimated"
        )
    _, sv, vt = np.linalg.svd(e_w, full_matrices=False)
    if sv.size < len(names) or sv.min() <= sv.max() * 1e-12:
        run.warnings.append(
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
    return _Statistics(s2, reduced_chi2, cov, std, corr)


def _estimates(
    nominal: RobotModel, model: RobotModel, names: list[str], std: np.ndarray
) -> tuple[ParameterEstimate, ...]:
    """Nominal, estimate and standard error per name, in interface units (mm, degrees,
    µrad/(N·m))."""
    nominal_vec = nominal.parameter_vector(names)
    est_vec = model.parameter_vector(names)
    out = []
    for i, name in enumerate(names):
        to_shown: Callable[[float], float] = float
        if is_compliance(name):
            to_shown = _microrad
        elif name.split(".", 1)[1] in ANGLE_FIELDS:
            to_shown = math.degrees
        out.append(
            ParameterEstimate(
                name, to_shown(nominal_vec[i]), to_shown(est_vec[i]), to_shown(std[i])
            )
        )
    return tuple(out)


def _microrad(value: float) -> float:
    """rad/(N·m) → µrad/(N·m)."""
    return value / RAD_PER_MICRORAD


def _result(
    prob: CalibrationProblem,
    model: RobotModel,
    run: _Run,
    robust_fit: _RobustFit,
    stats: _Statistics,
    robust: str,
    validation: MeasurementSet | None,
    start: float,
) -> CalibrationResult:
    """The :class:`CalibrationResult`: dependencies, residuals before/after, validation RMS,
    the 3σ note under plain least squares, status and message."""
    nominal, names, raw, s2 = prob.nominal, run.names, robust_fit.raw, stats.s2
    outliers = robust_fit.outliers
    deps, held = dependencies_at(prob, model, names)
    weak = [n for n in held if is_compliance(n)]
    if weak:
        held = [n for n in held if not is_compliance(n)]
        deps = deps + tuple(Dependency(n, (), ()) for n in weak)
        run.warnings.append(
            f"{weak}: no effect on these measurements at the nominal model (e.g. a vertical "
            "axis, or a payload on the joint's axis), only through small geometric deviations "
            "at the estimate; not estimated"
        )
    if held and run.selection is None:  # default set: the selection's trials say why
        run.warnings.append(f"identifiable but held at nominal (not in 'parameters'): {held}")
    before_pos, before_ori = prob.per_measurement(prob.raw_values(prob.values0))
    after_pos, after_ori = prob.per_measurement(raw)
    inlier_mask = np.ones(len(prob.kinds), dtype=bool)
    inlier_mask[list(outliers)] = False
    val_rms = val_before = None
    if validation is not None:
        vp = CalibrationProblem(nominal, validation, prob.noise)
        val_rms = rms(vp.per_measurement(vp.raw_residuals(model))[0])
        val_before = rms(vp.per_measurement(vp.raw_values(vp.values0))[0])
    if robust == "none":
        big = prob.chi2_per_measurement(raw) / (s2 if math.isfinite(s2) and s2 > 0 else 1.0)
        k = np.bincount(prob.row_pose, minlength=len(prob.kinds))
        n_big = int(np.sum(big > scipy.stats.chi2.ppf(OUTLIER_PROBABILITY, k)))
        if n_big:
            run.warnings.append(
                f"{n_big} measurement(s) lie beyond 3σ of the fit; robust='cauchy' (the service's"
                " default) flags gross errors instead of fitting them"
            )
    status: Status = "converged" if run.converged else "iteration_limit"
    message = (
        f"estimated {len(names)} parameters from {len(prob.kinds)} measurements "
        f"({prob.n_rows} rows) in {len(run.messages)} fit(s): {run.messages[-1]}"
    )
    if run.selection is not None and len(run.selection.trials) > 1:
        message += f"; parameter set: {run.selection.describe()}"
    return CalibrationResult(
        model=model,
        estimates=_estimates(nominal, model, names, stats.std),
        parameters=tuple(names),
        unidentifiable=tuple(d.name for d in deps),
        dependencies=deps,
        correlation=stats.correlation,
        covariance=stats.covariance,
        residuals_before=before_pos,
        residuals_after=after_pos,
        orientation_before_deg=before_ori,
        orientation_after_deg=after_ori,
        rms_before_mm=rms(before_pos),
        rms_after_mm=rms(after_pos),
        max_before_mm=float(before_pos.max()),
        max_after_mm=float(after_pos.max()),
        rms_after_inliers_mm=rms(after_pos[inlier_mask]),
        validation_rms_mm=val_rms,
        validation_rms_before_mm=val_before,
        outliers=outliers,
        sigma_scale=float(math.sqrt(s2)) if math.isfinite(s2) else math.nan,
        reduced_chi2=stats.reduced_chi2,
        iterations=run.iterations,
        status=status,
        message=message,
        elapsed_s=time.perf_counter() - start,
        warnings=tuple(run.warnings),
        selection=run.selection,
    )


def _calibrate(
    nominal: RobotModel,
    measurements: MeasurementSet,
    parameters: Sequence[str] | None,
    noise: Noise | None,
    robust: str,
    validation: MeasurementSet | None,
    max_iterations: int,
    criterion: Criterion = "bic",
    drop: bool = False,
    compliance: bool = False,
) -> CalibrationResult:
    """:func:`calibrate` in its steps: check, choose the parameters, fit (and grow the set),
    robust re-fit and outliers, statistics, result."""
    start = time.perf_counter()
    _check_inputs(nominal, measurements, validation, robust, max_iterations, compliance)
    sigma_known = noise is not None
    prob = CalibrationProblem(
        nominal, measurements, noise if noise is not None else Noise(), compliance
    )
    names, fixed = _choose_parameters(prob, nominal, parameters)
    run = _Run(base=prob.values0.copy(), names=names)
    enter_phase("fit")
    model = _fit_and_grow(prob, run, fixed, max_iterations, sigma_known, criterion, drop)
    dof = prob.n_rows - len(run.names)
    dof_factor = math.sqrt(prob.n_rows / dof) if dof > 0 else 1.0
    enter_phase("robust")
    robust_fit = _robust_refit(prob, run, robust, sigma_known, dof_factor, max_iterations)
    if robust != "none":
        model = prob.model_for(run.base)
    stats = _statistics(prob, model, run, robust_fit, robust, sigma_known)
    return _result(prob, model, run, robust_fit, stats, robust, validation, start)


#: The problem class under its former private name (tests and older callers).
_Problem = CalibrationProblem
