"""Whether a calibration fits its measurements, and if not, what to check.

A calibration whose residuals stay far above the measuring noise has not found the robot: the
data and the model disagree in a way no parameter change explains. That is almost always a
set-up mistake, so the diagnosis names the usual ones. Two signs, either enough:

* σ known (noise given): the inliers' reduced χ² (CONVENTIONS.md whitening) above
  :data:`MISFIT_REDUCED_CHI2`, i.e. residuals over twice the stated noise;
* a robust fit that flags more than :data:`MAX_OUTLIER_FRACTION` of the measurements: gross
  errors are rare, a misfit makes "outliers" of everything it cannot explain.
"""

from __future__ import annotations

import math

import numpy as np

from core.measurement_set import MeasurementSet
from core.robot import RobotModel

#: Residuals above 2 σ on average (χ²/dof = 4) are not noise.
MISFIT_REDUCED_CHI2 = 4.0
#: More flagged measurements than this are a misfit, not blunders.
MAX_OUTLIER_FRACTION = 0.2
#: What to check when the model does not fit (the usual set-up mistakes).
LIKELY_CAUSES = (
    "units: lengths in mm and angles in degrees (radians or metres give residuals like these)",
    "joint order and signs: q1 is the base joint, each reading in the model's sense and zero",
    "measure frame: values in the robot's base frame (a tracker in its own frame needs the"
    " base.* parameters identified), and x/y/z/position/pose as the rows were measured",
    "the robot: the nominal model of this robot (robot_id), with the tool that was measured",
    "the noise figure, if it was given: σ is one standard deviation per coordinate",
)


def misfit_reasons(
    reduced_chi2: float, sigma_known: bool, n_outliers: int, n_measurements: int
) -> list[str]:
    """Why the fit does not explain the measurements (empty when it does)."""
    reasons = []
    if sigma_known and math.isfinite(reduced_chi2) and reduced_chi2 > MISFIT_REDUCED_CHI2:
        reasons.append(
            f"the residuals are {math.sqrt(reduced_chi2):.3g}× the given noise σ"
            f" (reduced χ² {reduced_chi2:.3g})"
        )
    if n_measurements and n_outliers > MAX_OUTLIER_FRACTION * n_measurements:
        reasons.append(
            f"{n_outliers} of {n_measurements} measurements are flagged as outliers (more than"
            f" {MAX_OUTLIER_FRACTION:.0%}: a misfit, not gross errors)"
        )
    return reasons


def misfit_warning(reasons: list[str]) -> str:
    """One sentence: the reasons and the likely causes to check."""
    return (
        f"the calibrated model does not fit the measurements: {'; '.join(reasons)}. Check "
        + "; ".join(f"({i}) {c}" for i, c in enumerate(LIKELY_CAUSES, start=1))
    )


def position_residuals_mm(model: RobotModel, measurements: MeasurementSet) -> np.ndarray:
    """Signed position residuals ``model − measured`` per base axis x, y, z, array (N, 3) mm;
    NaN where a measurement does not measure that axis (an x reading has no y or z)."""
    from core.simulation import exact_values

    predicted = exact_values(model, measurements.q_deg, measurements.kinds)
    out = np.full((measurements.n_measurements, 3), np.nan)
    kinds = measurements.kinds
    full = (kinds == "position") | (kinds == "pose")
    out[full] = predicted[full, :3] - measurements.values[full, :3]
    for axis, kind in enumerate("xyz"):
        one = kinds == kind
        out[one, axis] = predicted[one, 0] - measurements.values[one, 0]
    return out
