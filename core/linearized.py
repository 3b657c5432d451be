"""Linearized calibration of many subsets of one measured pool: one Gauss–Newton step each.

Calibrating K subsets S_1 … S_K of one measured pool with :func:`core.estimation.calibrate`
costs K nonlinear fits. When a good estimate θ* is at hand (the fit of the whole pool), each
subset's least-squares optimum is one Gauss–Newton step away, up to second order in its
distance from θ*:

    Δ_S = argmin_Δ ‖ r*_S + E*_S Δ ‖₂,    θ_S = θ* + Δ_S

with ``r* = diag(1/σ) (f(θ*) − y)`` the whitened residual rows at θ* (model − measured, the sign
of :mod:`core.estimation`) and ``E* = diag(1/σ) ∂f/∂θ`` the whitened error-propagation matrix
of the seed's equations (4)–(6) at θ* (:func:`core.jacobian.error_propagation`), both
restricted to the rows of the subset's poses. This is the Gauss–Newton step
``(JᵀJ) p = −Jᵀr`` of Nocedal & Wright, *Numerical Optimization* (2nd ed., 2006), §10.3, solved
by an SVD least-squares solve (``numpy.linalg.lstsq``) rather than by the normal equations, so
that a rank-deficient subset gets the minimum-norm step and says so (``rank``).

E* and r* are computed once for the pool (:func:`linearize`); each subset then costs one small
least-squares solve on a row selection (:func:`calibrate_subsets`).
``tests/core/test_linearized.py`` checks the steps against ``calibrate`` subset by subset and
against the simulated truth.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from core.errors import EstimationError
from core.estimation import _Problem
from core.jacobian import error_propagation
from core.measurement_set import MeasurementSet
from core.measurements import Noise
from core.robot import RobotModel
from core.vocabulary import Outcome

__all__ = [
    "Linearization",
    "SubsetCalibration",
    "calibrate_subsets",
    "gauss_newton_subset",
    "linearize",
    "residual_rows",
]


def residual_rows(model: RobotModel, measurements: MeasurementSet) -> np.ndarray:
    """Unwhitened residual rows ``f(θ) − y`` of ``model`` (model minus measured).

    The rows are ``core.measurements.row_layout(measurements.kinds)``'s: position rows in mm,
    orientation rows (kind ``pose``) δφ in rad with ``R_model ≈ (I + [δφ]×) R_measured``. They
    are :mod:`core.estimation`'s own residuals (one definition of the sign); the norms per
    measurement are ``core.estimation.measurement_residuals``.

    Returns
    -------
    array, shape (m,).
    """
    return _Problem(model, measurements, Noise()).raw_residuals(model)


@dataclass(frozen=True)
class Linearization:
    """Whitened Jacobian and residuals of one measured pool at an estimate θ*.

    Attributes
    ----------
    model : the estimate θ* as a model.
    parameters : the estimated parameter names, in column order.
    theta : array (L,), θ* in internal units (mm, rad), in ``parameters`` order.
    E_w : array (m, L), whitened error propagation at θ*.
    r_w : array (m,), whitened residuals at θ*, model − measured (:func:`residual_rows`).
    row_pose : array (m,), the pool measurement of each row.
    """

    model: RobotModel
    parameters: tuple[str, ...]
    theta: np.ndarray
    E_w: np.ndarray
    r_w: np.ndarray
    row_pose: np.ndarray

    @property
    def n_measurements(self) -> int:
        """Measurements N of the pool (rows of ``row_pose`` refer to 0 … N − 1)."""
        return int(self.row_pose.max()) + 1 if self.row_pose.size else 0


def linearize(
    model: RobotModel,
    measurements: MeasurementSet,
    parameters: Sequence[str],
    noise: Noise,
) -> Linearization:
    """E* and r* of ``measurements`` at ``model`` (module docstring), whitened by ``noise``.

    Parameters
    ----------
    model : θ*, typically ``calibrate(nominal, measurements, ...).model``.
    measurements : the pool, N measurements.
    parameters : the parameters to step, names as in ``RobotModel.parameter_names``.
    noise : σ per position row (mm) and orientation row (degrees).
    """
    if not isinstance(measurements, MeasurementSet):
        raise EstimationError("expected a MeasurementSet", field="measurements")
    names = model.check_parameter_names(parameters)
    ep = error_propagation(model, measurements.q_deg, measurements.kinds, names, noise)
    r = residual_rows(model, measurements)
    return Linearization(
        model=model,
        parameters=tuple(names),
        theta=model.parameter_vector(names),
        E_w=np.ascontiguousarray(ep.E),
        r_w=r / noise.row_sigma(ep.row_component),
        row_pose=ep.row_pose,
    )


@dataclass(frozen=True, kw_only=True)
class SubsetCalibration(Outcome):
    """One Gauss–Newton step per subset from θ* (module docstring).

    Attributes
    ----------
    parameters : the stepped parameter names, in column order.
    theta : array (K, L), θ_S per subset, internal units (mm, rad).
    delta : array (K, L), Δ_S = θ_S − θ*.
    rank : array (K,), rank of E*_S; below L the step is the minimum-norm one and the subset
        does not identify every parameter (status ``partial``).
    base : the model θ* (every parameter not stepped keeps its value there).
    """

    parameters: tuple[str, ...]
    theta: np.ndarray
    delta: np.ndarray
    rank: np.ndarray
    base: RobotModel

    def model(self, k: int) -> RobotModel:
        """Subset ``k``'s calibrated model."""
        return self.base.with_parameters(self.parameters, self.theta[k])


def _subset_rows(lin: Linearization, subsets: Sequence[np.ndarray]) -> list[np.ndarray]:
    """Row indices of each subset (pool measurement indices), checked."""
    n = lin.n_measurements
    out = []
    for k, subset in enumerate(subsets):
        idx = np.asarray(subset)
        if idx.ndim != 1 or idx.size == 0 or not np.issubdtype(idx.dtype, np.integer):
            raise EstimationError("expected a non-empty list of integer indices", f"subsets[{k}]")
        if idx.min() < 0 or idx.max() >= n:
            raise EstimationError(f"expected indices in 0..{n - 1}", f"subsets[{k}]")
        out.append(np.flatnonzero(np.isin(lin.row_pose, idx)))
    return out


def calibrate_subsets(
    lin: Linearization, subsets: np.ndarray | Sequence[np.ndarray]
) -> SubsetCalibration:
    """Calibrate each subset of the pool by one Gauss–Newton step from θ* (module docstring).

    Parameters
    ----------
    lin : the pool linearized at θ* (:func:`linearize`).
    subsets : array (K, M) or K arrays of pool measurement indices (sizes may differ).

    Returns
    -------
    SubsetCalibration; status ``converged`` (every step is the linearized least-squares
    optimum) or ``partial`` (some subsets are rank-deficient, named in ``warnings``).
    """
    start = time.perf_counter()
    rows = _subset_rows(lin, list(subsets))
    n_params = len(lin.parameters)
    delta = np.empty((len(rows), n_params))
    rank = np.empty(len(rows), dtype=int)
    for k, r in enumerate(rows):  # one small solve per subset; the row counts differ
        step, _, rank[k], _ = np.linalg.lstsq(lin.E_w[r], lin.r_w[r], rcond=None)
        delta[k] = -step  # r* is model − measured: the step goes against it
    deficient = np.flatnonzero(rank < n_params)
    warnings: tuple[str, ...] = ()
    if deficient.size:
        warnings = (
            f"{deficient.size} of {len(rows)} subsets do not identify all {n_params} parameters "
            f"(first: subsets[{deficient[0]}], rank {rank[deficient[0]]}); their steps are "
            "minimum-norm",
        )
    return SubsetCalibration(
        parameters=lin.parameters,
        theta=lin.theta[None, :] + delta,
        delta=delta,
        rank=rank,
        base=lin.model,
        status="partial" if deficient.size else "converged",
        message=f"one Gauss-Newton step from the pool estimate for each of {len(rows)} subsets",
        iterations=1,
        elapsed_s=time.perf_counter() - start,
        warnings=warnings,
    )


def gauss_newton_subset(lin: Linearization, subset: np.ndarray) -> RobotModel:
    """The calibrated model of one subset (pool indices): :func:`calibrate_subsets` for K = 1."""
    return calibrate_subsets(lin, [subset]).model(0)
