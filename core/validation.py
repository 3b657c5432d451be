"""Held-out validation of a calibration: error on measurements the fit did not see.

Three sources, in order of preference:

* ``validation``: measurements the caller kept aside (:func:`validate`);
* ``holdout``: a seeded random fraction of the measurements set aside before fitting
  (:func:`holdout_split`, then :func:`validate` on the held part);
* ``cross_validation``: k-fold cross-validation (:func:`cross_validate`, k = 5 by default):
  the measurements are split into k seeded random folds; for each fold the model is fitted on the
  other k − 1 folds (the caller's ``fit``: the same fixed parameter set every time) and predicts
  the held fold. The figure is the RMS over every measurement of its out-of-fold prediction error
  (Hastie, Tibshirani & Friedman, *The Elements of Statistical Learning*, §7.10, eq. 7.48, with
  squared-error loss).

Errors are TCP position errors (mm): per measurement the norm of ``p_model − p_measured`` over
the coordinates it measures (:func:`core.residual_structure.signed_position_residuals`), so they
contain the measurement noise: with σ per coordinate the floor is ``σ·sqrt(k)`` for k measured
coordinates.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import numpy as np

from core.errors import EstimationError
from core.measurement_set import MeasurementSet
from core.residual_structure import signed_position_residuals
from core.robot import RobotModel
from core.vocabulary import Outcome

#: Folds of the default cross-validation.
DEFAULT_FOLDS = 5
#: Fewest measurements a held-out part may have.
MIN_HELD_OUT = 2

ValidationSource = Literal["validation", "holdout", "cross_validation"]


@dataclass(frozen=True, kw_only=True)
class ValidationReport(Outcome):
    """Position errors (mm) on held-out measurements, nominal and calibrated.

    Attributes
    ----------
    source : ``"validation"``, ``"holdout"`` or ``"cross_validation"`` (module docstring).
    n_measurements : measurements the figures are over.
    n_coordinates : position coordinates they measure (3 per position or pose, 1 per x/y/z), so
        that ``rms_after_mm · sqrt(n_measurements / n_coordinates)`` is per coordinate.
    rms_before_mm, max_before_mm : nominal model.
    rms_after_mm, max_after_mm : calibrated model (for cross-validation: each measurement
        predicted by the fit that did not see it).
    folds : k for cross-validation, else 1.
    fold_rms_mm : per fold RMS after (cross-validation only), else empty.
    errors_after_mm : array (n_measurements,), per measurement error after.
    """

    source: ValidationSource
    n_measurements: int
    n_coordinates: int
    rms_before_mm: float
    rms_after_mm: float
    max_before_mm: float
    max_after_mm: float
    folds: int = 1
    fold_rms_mm: tuple[float, ...] = ()
    errors_after_mm: np.ndarray


def position_errors_mm(model: RobotModel, measurements: MeasurementSet) -> np.ndarray:
    """Per measurement, the norm of the TCP position residual over its measured coordinates
    (mm), shape (N,)."""
    r = signed_position_residuals(model, measurements)
    return np.sqrt(np.nansum(r**2, axis=1))


def n_coordinates(measurements: MeasurementSet) -> int:
    """Position coordinates measured over the set (3 per position or pose, 1 per x/y/z)."""
    return int(np.sum(np.where(np.isin(measurements.kinds, ("pose", "position")), 3, 1)))


def _rms(x: np.ndarray) -> float:
    return float(math.sqrt(float(np.mean(x**2)))) if x.size else math.nan


def validate(
    nominal: RobotModel,
    calibrated: RobotModel,
    validation: MeasurementSet,
    source: ValidationSource = "validation",
) -> ValidationReport:
    """RMS and max position error (mm) of ``nominal`` and ``calibrated`` on ``validation``."""
    start = time.perf_counter()
    if len(validation) == 0:
        raise EstimationError("expected at least one validation measurement", field="validation")
    nominal.check_q(validation.q_deg, where="validation.q")
    before = position_errors_mm(nominal, validation)
    after = position_errors_mm(calibrated, validation)
    return ValidationReport(
        status="converged",
        message=f"{len(validation)} held-out measurements",
        elapsed_s=time.perf_counter() - start,
        source=source,
        n_measurements=len(validation),
        n_coordinates=n_coordinates(validation),
        rms_before_mm=_rms(before),
        rms_after_mm=_rms(after),
        max_before_mm=float(before.max()),
        max_after_mm=float(after.max()),
        errors_after_mm=after,
    )


def _check_seed(seed: int) -> int:
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise EstimationError(f"expected a non-negative integer, got {seed!r}", field="seed")
    return int(seed)


def holdout_mask(n: int, fraction: float, seed: int = 0) -> np.ndarray:
    """Which of n measurements are held out, shape (n,) bool: ``round(fraction · n)`` chosen at
    random (``numpy.random.default_rng(seed)``)."""
    try:
        frac = float(fraction)
    except (TypeError, ValueError):
        raise EstimationError(f"expected a number, got {fraction!r}", field="holdout") from None
    if not (0.0 < frac < 1.0) or not math.isfinite(frac):
        raise EstimationError(f"expected a fraction in (0, 1), got {fraction!r}", field="holdout")
    n_held = int(round(frac * n))
    if n_held < MIN_HELD_OUT or n - n_held < 1:
        raise EstimationError(
            f"a fraction {frac:g} of {n} measurements holds out {n_held}; at least "
            f"{MIN_HELD_OUT} must be held out and some kept for the fit",
            field="holdout",
        )
    rng = np.random.default_rng(_check_seed(seed))
    held = np.zeros(n, dtype=bool)
    held[rng.choice(n, size=n_held, replace=False)] = True
    return held


def holdout_split(
    measurements: MeasurementSet, fraction: float, seed: int = 0
) -> tuple[MeasurementSet, MeasurementSet]:
    """Split into (fit, held) parts by :func:`holdout_mask`; both keep the input order."""
    held = holdout_mask(len(measurements), fraction, seed)
    return measurements.subset(np.flatnonzero(~held)), measurements.subset(np.flatnonzero(held))


def fold_labels(n: int, folds: int, seed: int = 0) -> np.ndarray:
    """Fold of each of n measurements, shape (n,): a seeded random permutation dealt
    round-robin, so fold sizes differ by at most one."""
    labels = np.empty(n, dtype=int)
    labels[np.random.default_rng(_check_seed(seed)).permutation(n)] = np.arange(n) % folds
    return labels


def cross_validate(
    nominal: RobotModel,
    measurements: MeasurementSet,
    fit: Callable[[MeasurementSet], RobotModel],
    folds: int = DEFAULT_FOLDS,
    seed: int = 0,
) -> ValidationReport:
    """k-fold cross-validated position error (module docstring).

    Parameters
    ----------
    nominal : the nominal model (the ``before`` figures).
    measurements : the N measurements of the calibration.
    fit : fits a model to a subset of the measurements; it must estimate the same fixed parameter
        set whatever the subset (so the figure is that of one model, not of a search).
    folds : k, 2 ≤ k ≤ N / 2.
    seed : the fold assignment.
    """
    start = time.perf_counter()
    n = len(measurements)
    if isinstance(folds, bool) or not isinstance(folds, (int, np.integer)) or folds < 2:
        raise EstimationError(f"expected an integer ≥ 2, got {folds!r}", field="folds")
    if n < MIN_HELD_OUT * folds:
        raise EstimationError(
            f"{n} measurements are too few for {folds}-fold cross-validation (at least "
            f"{MIN_HELD_OUT * folds})",
            field="folds",
        )
    labels = fold_labels(n, int(folds), seed)
    after = np.empty(n)
    fold_rms = []
    for k in range(int(folds)):
        held = np.flatnonzero(labels == k)
        model = fit(measurements.subset(np.flatnonzero(labels != k)))
        err = position_errors_mm(model, measurements.subset(held))
        after[held] = err
        fold_rms.append(_rms(err))
    before = position_errors_mm(nominal, measurements)
    return ValidationReport(
        status="converged",
        message=f"{folds}-fold cross-validation over {n} measurements",
        iterations=int(folds),
        elapsed_s=time.perf_counter() - start,
        source="cross_validation",
        n_measurements=n,
        n_coordinates=n_coordinates(measurements),
        rms_before_mm=_rms(before),
        rms_after_mm=_rms(after),
        max_before_mm=float(before.max()),
        max_after_mm=float(after.max()),
        folds=int(folds),
        fold_rms_mm=tuple(fold_rms),
        errors_after_mm=after,
    )
