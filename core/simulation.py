"""Simulated measurements from a "real" robot model: the ground truth of tests and studies.

The measured value is the real model's TCP (CONVENTIONS.md), plus Gaussian noise:

* position coordinates: ``N(0, σ_p²)`` per coordinate (mm);
* pose orientation: ``R_meas = exp([δφ]×) · R_real`` with ``δφ ~ N(0, σ_o² I)`` (rad, base
  frame; the convention of a δφ row), reported as rx, ry, rz in degrees.

Optionally a fraction of the measurements get a gross error of ``outlier_mm`` (a 1-row kind: ±
that value; a position or pose: a random direction of that length on its position part).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from core.errors import InputError
from core.frames import matrix_from_rpy_rad, rpy_rad_from_matrix
from core.kinematics import forward_kinematics
from core.measurement_set import MeasurementSet
from core.measurements import Noise, check_kinds
from core.robot import RobotModel

_COORD = {"x": 0, "y": 1, "z": 2}


@dataclass(frozen=True)
class SimulatedMeasurements:
    """Simulated measurements and the truth behind them.

    Attributes
    ----------
    measurements : the simulated set (what a cell would record).
    exact : the same without noise or gross errors (the real model's values).
    gross : array (N,) bool, the measurements given a gross error.
    """

    measurements: MeasurementSet
    exact: MeasurementSet
    gross: np.ndarray


def _rotation_from_vector(phi: np.ndarray) -> np.ndarray:
    """Rodrigues: ``exp([φ]×)``, φ (..., 3) rad → (..., 3, 3)."""
    angle = np.linalg.norm(phi, axis=-1)
    safe = np.where(angle > 0, angle, 1.0)
    k = phi / safe[..., None]
    kx = np.zeros(phi.shape[:-1] + (3, 3))
    kx[..., 0, 1], kx[..., 0, 2] = -k[..., 2], k[..., 1]
    kx[..., 1, 0], kx[..., 1, 2] = k[..., 2], -k[..., 0]
    kx[..., 2, 0], kx[..., 2, 1] = -k[..., 1], k[..., 0]
    s, c = np.sin(angle)[..., None, None], np.cos(angle)[..., None, None]
    return np.eye(3) + s * kx + (1.0 - c) * (kx @ kx)


def exact_values(real: RobotModel, q_deg: np.ndarray, kinds: np.ndarray) -> np.ndarray:
    """Noise-free values of the real model, shape (N, 6), NaN-padded (core.measurement_set)."""
    transforms = forward_kinematics(real, q_deg)
    values = np.full((transforms.shape[0], 6), np.nan)
    pos = transforms[:, :3, 3]
    full = (kinds == "position") | (kinds == "pose")
    values[full, :3] = pos[full]
    pose = kinds == "pose"
    values[pose, 3:] = np.degrees(rpy_rad_from_matrix(transforms[pose, :3, :3]))
    for kind, coord in _COORD.items():
        sel = kinds == kind
        values[sel, 0] = pos[sel, coord]
    return values


def simulate(
    real: RobotModel,
    q_deg: np.ndarray,
    kinds: str | Sequence[str],
    noise: Noise | None = None,
    seed: int | None = None,
    outlier_fraction: float = 0.0,
    outlier_mm: float = 0.0,
    rng: np.random.Generator | None = None,
) -> SimulatedMeasurements:
    """Simulate measurements of ``real`` and keep the truth (see :func:`simulate_measurements`)."""
    q = real.check_q(q_deg)
    n_meas = q.shape[0]
    kinds_arr = check_kinds(kinds, n_meas)
    if not (0.0 <= float(outlier_fraction) <= 1.0):
        raise InputError(
            f"expected a number in [0, 1], got {outlier_fraction}", field="outlier_fraction"
        )
    if not np.isfinite(outlier_mm) or outlier_mm < 0:
        raise InputError(
            f"expected a non-negative finite number, got {outlier_mm}", field="outlier_mm"
        )
    if rng is None:
        rng = np.random.default_rng(seed)
    exact = exact_values(real, q, kinds_arr)
    values = exact.copy()
    if noise is not None:
        n_pos = np.where(np.isin(kinds_arr, ("pose", "position")), 3, 1)
        pos_noise = rng.normal(0.0, noise.position_mm, size=(n_meas, 3))
        mask = np.arange(3)[None, :] < n_pos[:, None]
        values[:, :3] = np.where(mask, values[:, :3] + pos_noise, values[:, :3])
        pose = np.flatnonzero(kinds_arr == "pose")
        if pose.size:
            phi = rng.normal(0.0, np.radians(noise.orientation_deg), size=(pose.size, 3))
            r_real = matrix_from_rpy_rad(np.radians(exact[pose, 3:]))
            r_meas = _rotation_from_vector(phi) @ r_real
            values[pose, 3:] = np.degrees(rpy_rad_from_matrix(r_meas))
    gross = np.zeros(n_meas, dtype=bool)
    n_gross = int(round(float(outlier_fraction) * n_meas))
    if n_gross and outlier_mm > 0:
        idx = rng.choice(n_meas, size=n_gross, replace=False)
        gross[idx] = True
        direction = rng.normal(size=(n_gross, 3))
        direction /= np.linalg.norm(direction, axis=1, keepdims=True)
        one_row = ~np.isin(kinds_arr[idx], ("pose", "position"))
        sign = np.where(rng.random(n_gross) < 0.5, -1.0, 1.0)
        values[idx[one_row], 0] += sign[one_row] * outlier_mm
        values[idx[~one_row], :3] += outlier_mm * direction[~one_row]
    return SimulatedMeasurements(
        measurements=MeasurementSet(q, kinds_arr, values),
        exact=MeasurementSet(q, kinds_arr, exact),
        gross=gross,
    )


def simulate_measurements(
    real: RobotModel,
    q_deg: np.ndarray,
    kinds: str | Sequence[str],
    noise: Noise | None = None,
    seed: int | None = None,
    outlier_fraction: float = 0.0,
    outlier_mm: float = 0.0,
    rng: np.random.Generator | None = None,
) -> MeasurementSet:
    """Measurements a cell would record on the ``real`` robot at joint readings ``q_deg``.

    Parameters
    ----------
    real : the robot taken as truth (e.g. ``load_example("seed", "real")``).
    q_deg : array, shape (N, n), joint readings in degrees.
    kinds : one measurement kind for all, or one per measurement.
    noise : σ per coordinate (mm) and per orientation axis (degrees); None: noise-free.
    seed, rng : randomness (``rng`` wins when both are given); same seed, same measurements.
    outlier_fraction : fraction of the measurements (rounded) given a gross error.
    outlier_mm : size of a gross error (mm).

    Returns
    -------
    MeasurementSet with values in interface units (core.measurement_set).
    """
    return simulate(real, q_deg, kinds, noise, seed, outlier_fraction, outlier_mm, rng).measurements


@dataclass(frozen=True)
class Perturbation:
    """How far a simulated "real" robot lies from its nominal model: every geometric parameter
    shifted by an independent ``N(0, σ²)``, σ = ``length_mm`` for lengths (mm) and ``angle_deg``
    for angles (degrees); ``seed`` makes it reproducible."""

    length_mm: float = 0.5
    angle_deg: float = 0.05
    seed: int | None = 0


def perturbed_robot(
    nominal: RobotModel, perturbation: Perturbation, parameters: Sequence[str] | None = None
) -> RobotModel:
    """A "real" robot to try calibration on: ``nominal`` with ``parameters`` (default: every
    geometric parameter) shifted at random as :class:`Perturbation` says."""
    from core.errors import InputError
    from core.robot import ANGLE_FIELDS

    for name in ("length_mm", "angle_deg"):
        value = getattr(perturbation, name)
        if not (np.isfinite(value) and value >= 0):
            raise InputError(f"expected a non-negative finite number, got {value}", field=name)
    names = nominal.parameter_names() if parameters is None else list(parameters)
    nominal.check_parameter_names(names)
    angle = np.array([n.partition(".")[2] in ANGLE_FIELDS for n in names])
    sigma = np.where(angle, np.radians(perturbation.angle_deg), perturbation.length_mm)
    shift = np.random.default_rng(perturbation.seed).normal(size=len(names)) * sigma
    real = nominal.with_parameters(names, nominal.parameter_vector(names) + shift)
    return replace(real, name=f"{nominal.name} (perturbed, seed {perturbation.seed})")
