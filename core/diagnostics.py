"""Misconfiguration detectors: named warnings that say what in the input to check.

Most set-up mistakes leave data that no geometric model fits, and that fit well once the mistake
is undone. So the detectors are *hypotheses*: each undoes one mistake (joint readings given in
radians, two joint columns swapped, a joint's sign flipped, positions in metres, the measured
coordinate labelled with the wrong axis, ``base.*`` held while the instrument measures in its own
frame) and re-fits with a short fit (:func:`quick_fit`). When the input fits badly and the best
hypothesis fits :data:`IMPROVEMENT_FACTOR` times better (reduced χ²), that hypothesis — and only
that one — is reported; the search stops at the first hypothesis that fits the noise. The input's
own fit is the calibration (its position χ²); hypotheses are screened with the linearized fit and
the best is confirmed with a short Levenberg–Marquardt fit. Radians are
tried only when every joint reading is within ±2π. Metres are different: a robot shrunk 1000×
fits positions in metres as well as the real one fits them in mm, so the residual cannot tell;
positions whose median size is under :data:`METRES_RATIO` of the robot's, that fit the model
once × 1000, are reported as ``metres``.

A cyclic relabelling of x, y, z is a rotation of the base frame: with ``base.*`` estimated it is
absorbed, harmlessly, and not detectable; a swap of two axes (a reflection) is.

Two more detectors read the calibration itself:

* ``too_few_measurements``: fewer than :data:`MIN_ROWS_PER_PARAMETER` rows per estimated
  parameter (the fit then follows the noise: its residual underestimates the error elsewhere);
* ``implausible_change``: a link length (|a|, |d|, tool offset) moved by more than
  :data:`IMPLAUSIBLE_FRACTION` of its nominal value (of the robot's longest link for a zero
  nominal), or an angle by more than :data:`IMPLAUSIBLE_ANGLE_DEG`; ``base.*`` and joint 1's
  base-like offsets are exempt (an instrument's frame can be anywhere). Not reported when a
  hypothesis explains the data: the large moves are then its consequence.

The short fit uses the position rows only (every kind has them), whitened by the position σ, and
the parameters identifiable at nominal (:func:`core.identifiability.identify`) or the caller's
fixed set. By default it is the linearized fit (one Gauss–Newton step from nominal with the
analytic Jacobian of :mod:`core.jacobian`, ``numpy.linalg.lstsq``): nominal errors of a real
robot are small, so a right hypothesis fits to the noise in one step and a wrong one does not;
with :data:`QUICK_EVALUATIONS` > 1 it is ``scipy.optimize.least_squares`` (Levenberg–Marquardt)
for that many evaluations.
"""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import scipy.optimize
import scipy.stats

from core.errors import InputError
from core.identifiability import identify
from core.jacobian import error_propagation
from core.kinematics import tcp_positions
from core.measurement_set import MeasurementSet
from core.measurements import Noise, rows_per_pose
from core.residual_structure import signed_position_residuals
from core.robot import ANGLE_FIELDS, RobotModel
from core.vocabulary import Outcome

#: A hypothesis is reported when its reduced χ² is this many times smaller than the input's.
IMPROVEMENT_FACTOR = 10.0
#: σ known: hypotheses are tried only when the input's reduced χ² exceeds this quantile of χ²_ν/ν.
BAD_FIT_PROBABILITY = 0.999
#: No σ given: an RMS residual per coordinate below this (mm) counts as fitting the data (no
#: instrument used for robot calibration is this coarse, every misconfiguration is far coarser).
UNKNOWN_SIGMA_FIT_MM = 1.0
#: Function evaluations of a screening fit (1: the linearized fit, one Gauss–Newton step).
QUICK_EVALUATIONS = 1
#: Function evaluations of the short fit that confirms the best hypothesis.
CONFIRM_EVALUATIONS = 30
#: Joint readings all within this many units look like radians (2π and a margin).
RADIAN_LIMIT = 2 * math.pi + 0.01
#: Positions look like metres when their median size is below this fraction of the robot's.
METRES_RATIO = 0.01
#: Fewest measurement rows per estimated parameter.
MIN_ROWS_PER_PARAMETER = 3.0
#: A link length moving by more than this fraction of its nominal value is implausible.
IMPLAUSIBLE_FRACTION = 0.10
#: An angle moving by more than this is implausible (degrees).
IMPLAUSIBLE_ANGLE_DEG = 10.0
#: Lengths with a nominal |value| below this (mm) are judged against the longest link instead.
_SMALL_LENGTH_MM = 1.0
_AXES = ("x", "y", "z")
#: Joint-1 parameters interchangeable with the base frame (they precede joint 1's motion or act
#: along / about its axis), so an instrument frame far from the base moves them freely.
_BASE_LIKE = {
    "dh_hayati": ("j1.theta", "j1.d"),
    "dh": ("j1.theta", "j1.d"),
    "mdh": ("j1.theta", "j1.d", "j1.a", "j1.alpha"),
    "urdf": tuple(f"j1.{k}" for k in ("x", "y", "z", "rx", "ry", "rz")),
}


@dataclass(frozen=True)
class Finding:
    """One detected misconfiguration.

    code : the detector (``joint_radians``, ``joints_swapped``, ``joint_sign``, ``metres``,
        ``measure_mismatch``, ``base_not_estimated``, ``too_few_measurements``,
        ``implausible_change``).
    message : what looks wrong and what to check, one or two sentences.
    evidence : the figure behind it (χ² improvement factor, rows per parameter, largest move).
    """

    code: str
    message: str
    evidence: float


@dataclass(frozen=True, kw_only=True)
class Diagnosis(Outcome):
    """The findings of every detector (none: no sign of a misconfiguration).

    baseline_chi2 : reduced χ² of the short fit of the input as given (position rows; with no σ
        given, in units of the unit row weight).
    tried : the hypotheses re-fitted, each with its reduced χ².
    """

    findings: tuple[Finding, ...]
    baseline_chi2: float
    tried: tuple[tuple[str, float], ...]


@dataclass(frozen=True)
class _Hypothesis:
    code: str
    measurements: MeasurementSet
    message: str
    extra: tuple[str, ...] = ()  # parameters added to the fixed set


def _position_kinds(kinds: np.ndarray) -> np.ndarray:
    return np.where(kinds == "pose", "position", kinds)


@dataclass(frozen=True)
class QuickFit:
    """A short least-squares fit on position rows: its reduced χ² and parameters."""

    reduced_chi2: float
    parameters: tuple[str, ...]
    model: RobotModel


def quick_fit(
    nominal: RobotModel,
    measurements: MeasurementSet,
    sigma_mm: float,
    parameters: Sequence[str] | None = None,
    evaluations: int = QUICK_EVALUATIONS,
) -> QuickFit:
    """Short Levenberg–Marquardt fit of the position rows (module docstring); ``parameters``
    default to those identifiable at nominal. Reduced χ² = Σ (r/σ)² / (m − L)."""
    q = measurements.q_deg
    kinds = _position_kinds(measurements.kinds)
    if parameters is None:
        all_names = nominal.parameter_names()
        e0 = error_propagation(nominal, q, kinds, all_names).E
        names = list(identify(e0, all_names).identifiable)
    else:
        names = list(parameters)
    m = int(rows_per_pose(kinds).sum())
    if m <= len(names):
        return QuickFit(math.nan, tuple(names), nominal)
    start = nominal.parameter_vector(names)
    pos_set = MeasurementSet(q, kinds, measurements.values)

    def model_of(theta: np.ndarray) -> RobotModel:
        return nominal.with_parameters(names, theta)

    def fun(theta: np.ndarray) -> np.ndarray:
        r = signed_position_residuals(model_of(theta), pos_set).ravel()
        return r[np.isfinite(r)] / sigma_mm

    def jac(theta: np.ndarray) -> np.ndarray:
        return error_propagation(model_of(theta), q, kinds, names).E / sigma_mm

    if evaluations <= 1:  # one Gauss–Newton step from nominal: the linearized fit
        r0, e0 = fun(start), jac(start)
        step, *_ = np.linalg.lstsq(e0, -r0, rcond=None)
        r1 = r0 + e0 @ step
        return QuickFit(float(r1 @ r1 / (m - len(names))), tuple(names), model_of(start + step))
    res = scipy.optimize.least_squares(
        fun, start, jac=jac, method="lm", x_scale="jac", max_nfev=evaluations
    )
    return QuickFit(float(np.sum(res.fun**2) / (m - len(names))), tuple(names), model_of(res.x))


def _with_q(ms: MeasurementSet, q: np.ndarray) -> MeasurementSet:
    return MeasurementSet(q, ms.kinds, ms.values)


def _within_limits(nominal: RobotModel, q: np.ndarray) -> bool:
    lim = nominal.joint_limits_deg()
    return bool(np.all((q >= lim[:, 0] - 1e-9) & (q <= lim[:, 1] + 1e-9)))


def _hypotheses(
    nominal: RobotModel, ms: MeasurementSet, fixed: Sequence[str] | None
) -> list[_Hypothesis]:
    """Every undo-one-mistake variant of the input that can apply (module docstring)."""
    out: list[_Hypothesis] = []
    q = ms.q_deg
    n = q.shape[1]
    if np.all(np.abs(q) <= RADIAN_LIMIT) and np.ptp(q) > 0:
        out.append(
            _Hypothesis(
                "joint_radians",
                _with_q(ms, np.degrees(q)),
                "the joint readings look like radians (all within ±2π) and fit far better read as "
                "radians: give q in degrees",
            )
        )
    for i, j in itertools.combinations(range(n), 2):
        swapped = q.copy()
        swapped[:, [i, j]] = q[:, [j, i]]
        if _within_limits(nominal, swapped):
            out.append(
                _Hypothesis(
                    "joints_swapped",
                    _with_q(ms, swapped),
                    f"the data fit far better with joint columns {i + 1} and {j + 1} "
                    "swapped: check the order of the joint readings",
                )
            )
    for i in range(n):
        flipped = q.copy()
        flipped[:, i] = -q[:, i]
        if _within_limits(nominal, flipped):
            out.append(
                _Hypothesis(
                    "joint_sign",
                    _with_q(ms, flipped),
                    f"the data fit far better with joint {i + 1}'s sign flipped: check its "
                    "direction (the controller's sign convention against the model's axis)",
                )
            )
    out += _measure_hypotheses(ms)
    if fixed is not None:
        base = [f"base.{k}" for k in ("x", "y", "z", "rx", "ry", "rz")]
        if not set(base) & set(fixed):
            out.append(
                _Hypothesis(
                    "base_not_estimated",
                    ms,
                    "the measurements fit far better with base.* estimated: they seem to be in "
                    "a frame far from the robot base (e.g. the tracker's own); add base.x … "
                    "base.rz to 'parameters' or give the measurements in the base frame",
                    extra=tuple(base),
                )
            )
    return out


def _position_values(ms: MeasurementSet) -> np.ndarray:
    full = np.isin(ms.kinds, ("pose", "position"))
    return np.concatenate([ms.values[full, :3].ravel(), ms.values[~full, 0]])


def _in_metres(nominal: RobotModel, ms: MeasurementSet) -> MeasurementSet | None:
    """The set × 1000 when its positions are far smaller than the robot (module docstring):
    a geometric fit cannot tell metres from mm itself, since a robot shrunk 1000× fits them."""
    values = _position_values(ms)
    robot = float(np.median(np.linalg.norm(tcp_positions(nominal, ms.q_deg), axis=1)))
    if not values.size or np.median(np.abs(values)) >= METRES_RATIO * robot:
        return None
    scaled = ms.values.copy()
    scaled[:, :3] *= 1000.0
    return MeasurementSet(ms.q_deg, ms.kinds, scaled)


def _measure_hypotheses(ms: MeasurementSet) -> list[_Hypothesis]:
    """Relabel the single coordinates (x/y/z kinds) or permute the x, y, z value columns
    (position and pose kinds) by each non-identity permutation."""
    out = []
    single = np.isin(ms.kinds, _AXES)
    full = ~single
    for perm in itertools.permutations(range(3)):
        if perm == (0, 1, 2):
            continue
        mapping = ", ".join(f"{_AXES[a]}→{_AXES[b]}" for a, b in enumerate(perm) if a != b)
        if single.any():
            kinds = ms.kinds.copy()
            for a, b in enumerate(perm):
                kinds[ms.kinds == _AXES[a]] = _AXES[b]
            out.append(
                _Hypothesis(
                    "measure_mismatch",
                    MeasurementSet(ms.q_deg, kinds, ms.values),
                    f"the single-coordinate values fit far better relabelled {mapping}: check the "
                    "'measure' of each row against the axis the instrument measured (with "
                    "base.* estimated a rotation of the frame absorbs the rest, so another "
                    "exchange of two axes may be the one made)",
                )
            )
        if full.any():
            values = ms.values.copy()
            rows = np.flatnonzero(full)
            values[np.ix_(rows, np.array(perm))] = ms.values[np.ix_(rows, np.arange(3))]
            out.append(
                _Hypothesis(
                    "measure_mismatch",
                    MeasurementSet(ms.q_deg, ms.kinds, values),
                    f"the position values fit far better with their columns read as {mapping}: "
                    "check the order of x, y, z in the measurements (with base.* estimated a "
                    "rotation of the frame absorbs the rest, so another exchange of two axes "
                    "may be the one made)",
                )
            )
    return out


_METRES_MESSAGE = (
    "the positions look like metres (their median size is under {ratio:.0%} of the robot's) "
    "and fit the model as mm once × 1000: give positions in mm"
)


def _too_few(n_rows: int, n_params: int) -> Finding | None:
    if n_params and n_rows < MIN_ROWS_PER_PARAMETER * n_params:
        return Finding(
            "too_few_measurements",
            f"{n_rows} measurement rows for {n_params} parameters ({n_rows / n_params:.2g} per "
            f"parameter, fewer than {MIN_ROWS_PER_PARAMETER:g}): the fit follows the noise and "
            "its residual understates the error elsewhere; add measurements or estimate fewer "
            "parameters",
            n_rows / n_params,
        )
    return None


def _implausible(
    nominal: RobotModel, calibrated: RobotModel, names: Sequence[str]
) -> Finding | None:
    exempt = _BASE_LIKE.get(nominal.convention, ())
    names = [n for n in names if not n.startswith("base.") and n not in exempt]
    if not names:
        return None
    nom = nominal.parameter_vector(names)
    est = calibrated.parameter_vector(names)
    lengths = [
        n
        for n in nominal.parameter_names()
        if not n.startswith("base.") and n.split(".", 1)[1] not in ANGLE_FIELDS
    ]
    longest = float(np.max(np.abs(nominal.parameter_vector(lengths)), initial=0.0))
    moves = []
    for name, a, b in zip(names, nom, est, strict=True):
        if name.split(".", 1)[1] in ANGLE_FIELDS:
            move = abs(math.degrees(b - a))
            if move > IMPLAUSIBLE_ANGLE_DEG:
                moves.append((move / IMPLAUSIBLE_ANGLE_DEG, f"{name} by {move:.3g}°"))
        else:
            ref = abs(a) if abs(a) >= _SMALL_LENGTH_MM else longest
            if ref > 0 and abs(b - a) > IMPLAUSIBLE_FRACTION * ref:
                moves.append(
                    (
                        abs(b - a) / (IMPLAUSIBLE_FRACTION * ref),
                        f"{name} by {b - a:+.4g} mm ({abs(b - a) / ref:.0%})",
                    )
                )
    if not moves:
        return None
    moves.sort(reverse=True)
    listed = "; ".join(text for _, text in moves[:6])
    return Finding(
        "implausible_change",
        f"the calibration moved parameters by implausible amounts ({listed}; limits "
        f"{IMPLAUSIBLE_FRACTION:.0%} of a length, {IMPLAUSIBLE_ANGLE_DEG:g}°): check the "
        "nominal model (units, convention, joint zero positions) against the robot",
        moves[0][0],
    )


def diagnose(
    nominal: RobotModel,
    measurements: MeasurementSet,
    noise: Noise | None = None,
    parameters: Sequence[str] | None = None,
    calibrated: RobotModel | None = None,
    estimated: Sequence[str] | None = None,
    progress: Callable[[str], None] | None = None,
) -> Diagnosis:
    """Run every detector (module docstring).

    Parameters
    ----------
    nominal : the nominal model the calibration started from.
    measurements : the measurements as given.
    noise : the σ given to the calibration, or None.
    parameters : the caller's fixed parameter list, or None (the identifiable set).
    calibrated, estimated : the calibrated model and the names it estimated, for
        ``implausible_change`` and ``too_few_measurements`` (skipped when absent).
    progress : called with each hypothesis' code before its fit (for cancellation hooks).
    """
    start = time.perf_counter()
    sigma = noise.position_mm if noise is not None else 1.0
    fixed = list(parameters) if parameters is not None else None
    m = int(rows_per_pose(_position_kinds(measurements.kinds)).sum())
    fits = 0
    if calibrated is not None and estimated is not None and m > len(estimated):
        # The calibration itself is the input's fit: its position χ², no extra fit.
        r = signed_position_residuals(calibrated, measurements)
        dof = m - len(estimated)
        base_chi2 = float(np.nansum((r / sigma) ** 2) / dof)
    else:
        base = quick_fit(nominal, measurements, sigma, fixed, evaluations=CONFIRM_EVALUATIONS)
        fits += 1
        dof = m - len(base.parameters)
        base_chi2 = base.reduced_chi2
    findings: list[Finding] = []
    tried: list[tuple[str, float]] = []
    limit = UNKNOWN_SIGMA_FIT_MM**2  # no σ given: unit weights, residuals in mm
    if noise is not None and dof > 0:
        limit = float(scipy.stats.chi2.ppf(BAD_FIT_PROBABILITY, dof) / dof)
    metres = _in_metres(nominal, measurements)
    if metres is not None:
        fit = quick_fit(nominal, metres, sigma, fixed, evaluations=CONFIRM_EVALUATIONS)
        fits += 1
        tried.append(("metres", fit.reduced_chi2))
        if fit.reduced_chi2 <= limit:
            findings.append(Finding("metres", _METRES_MESSAGE.format(ratio=METRES_RATIO), 1e3))
    if not findings and base_chi2 > limit and math.isfinite(base_chi2):
        # Screen every hypothesis with the linearized fit, confirm the best with a short one.
        best: tuple[float, _Hypothesis, list[str] | None] | None = None
        for hyp in _hypotheses(nominal, measurements, fixed):
            if progress is not None:
                progress(hyp.code)
            names = None if fixed is None else fixed + [n for n in hyp.extra if n not in fixed]
            try:
                fit = quick_fit(nominal, hyp.measurements, sigma, names)
            except InputError:  # the variant is not a valid input (e.g. a q outside limits)
                continue
            fits += 1
            tried.append((hyp.code, fit.reduced_chi2))
            if math.isfinite(fit.reduced_chi2) and (best is None or fit.reduced_chi2 < best[0]):
                best = (fit.reduced_chi2, hyp, names)
            if best is not None and best[0] <= limit:
                break  # fits the noise: nothing can be far better (hypotheses are exclusive)
        if best is not None:
            confirm = quick_fit(
                nominal, best[1].measurements, sigma, best[2], evaluations=CONFIRM_EVALUATIONS
            )
            fits += 1
            chi2 = min(confirm.reduced_chi2, best[0])
            if chi2 * IMPROVEMENT_FACTOR <= base_chi2:
                factor = base_chi2 / chi2
                findings.append(
                    Finding(
                        best[1].code,
                        f"{best[1].message} (reduced χ² {factor:.3g}× smaller)",
                        factor,
                    )
                )
    explained = bool(findings)
    n_params = len(estimated) if estimated is not None else 0
    few = _too_few(m, n_params)
    if few is not None:
        findings.append(few)
    if calibrated is not None and estimated is not None and not explained:
        moved = _implausible(nominal, calibrated, estimated)
        if moved is not None:
            findings.append(moved)
    return Diagnosis(
        status="converged",
        message=f"{len(findings)} finding(s) from {fits} short fit(s)",
        iterations=fits,
        elapsed_s=time.perf_counter() - start,
        warnings=tuple(f.message for f in findings),
        findings=tuple(findings),
        baseline_chi2=base_chi2,
        tried=tuple(tried),
    )
