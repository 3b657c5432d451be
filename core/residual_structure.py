"""Signed TCP position residuals of a model, and tests for structure left in them.

After a correct calibration the residuals are noise: no mean along a base axis and no trend with
any joint reading. A significant per-axis mean (bias) says a frame offset is missing from the
estimated set (e.g. ``base.*`` held while the instrument measures in its own frame); a trend with
a joint reading says the model misses an effect of that joint (a gear-ratio / scale error, a
wrong joint direction) that no geometric offset absorbs.

Both tests are two-sided at :data:`STRUCTURE_ALPHA`, Bonferroni-corrected over the tests made,
and flag only effects of at least :data:`MIN_EFFECT` residual standard deviations (bias) or of
at least :data:`MIN_CORRELATION` (trend), so that a huge data set does not flag a harmless
micrometre.

* bias: one-sample Student t-test of the axis' residuals against 0 (``scipy.stats.ttest_1samp``);
* trend: Pearson correlation of the axis' residuals with the joint reading, t-test of
  ``r·sqrt((n−2)/(1−r²))`` (``scipy.stats.pearsonr``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.stats

from core.kinematics import tcp_positions
from core.measurement_set import MeasurementSet
from core.robot import RobotModel

#: Family-wise significance level of the structure tests.
STRUCTURE_ALPHA = 1e-3
#: Smallest bias flagged, in residual standard deviations of that axis.
MIN_EFFECT = 0.25
#: Smallest |correlation| of a residual with a joint reading flagged as a trend.
MIN_CORRELATION = 0.3
#: Fewest residuals on an axis for a test to be made.
MIN_SAMPLES = 8
AXES = ("x", "y", "z")
_COORD = {"x": 0, "y": 1, "z": 2}


def signed_position_residuals(model: RobotModel, measurements: MeasurementSet) -> np.ndarray:
    """Model TCP minus measured, per measured coordinate (mm), shape (N, 3); NaN where a
    measurement does not measure that coordinate (a jig measuring only z: x and y are NaN)."""
    p = tcp_positions(model, measurements.q_deg)
    kinds = measurements.kinds
    out = np.full_like(p, np.nan)
    full = np.isin(kinds, ("pose", "position"))
    out[full] = p[full] - measurements.values[full, :3]
    for kind, c in _COORD.items():
        sel = kinds == kind
        out[sel, c] = p[sel, c] - measurements.values[sel, 0]
    return out


@dataclass(frozen=True)
class AxisBias:
    """A significant mean residual on one base axis."""

    axis: str
    mean_mm: float
    p_value: float


@dataclass(frozen=True)
class JointTrend:
    """A significant correlation of one axis' residual with one joint's reading."""

    axis: str
    joint: int  # 1-based
    correlation: float
    p_value: float


@dataclass(frozen=True)
class ResidualStructure:
    """What the residuals show beyond noise (empty tuples: nothing significant).

    tests : how many tests were made (the Bonferroni factor).
    """

    biases: tuple[AxisBias, ...]
    trends: tuple[JointTrend, ...]
    tests: int


def residual_structure(residuals: np.ndarray, q_deg: np.ndarray) -> ResidualStructure:
    """Per-axis bias and joint trends of signed residuals (N, 3) (NaN: not measured) at joint
    readings ``q_deg`` (N, n), degrees (module docstring for the tests)."""
    residuals = np.asarray(residuals, dtype=float)
    q = np.asarray(q_deg, dtype=float)
    usable = []
    for a in range(3):
        mask = np.isfinite(residuals[:, a])
        if mask.sum() >= MIN_SAMPLES and np.std(residuals[mask, a]) > 0:
            usable.append((a, mask))
    moving = [j for j in range(q.shape[1]) if q.shape[0] and np.ptp(q[:, j]) > 0]
    tests = len(usable) * (1 + len(moving))
    if not tests:
        return ResidualStructure((), (), 0)
    alpha = STRUCTURE_ALPHA / tests
    biases, trends = [], []
    for a, mask in usable:
        r = residuals[mask, a]
        test = scipy.stats.ttest_1samp(r, 0.0)
        if test.pvalue < alpha and abs(r.mean()) >= MIN_EFFECT * r.std(ddof=1):
            biases.append(AxisBias(AXES[a], float(r.mean()), float(test.pvalue)))
        for j in moving:
            qj = q[mask, j]
            if np.ptp(qj) == 0:
                continue
            corr = scipy.stats.pearsonr(qj, r)
            if corr.pvalue < alpha and abs(corr.statistic) >= MIN_CORRELATION:
                trends.append(JointTrend(AXES[a], j + 1, float(corr.statistic), float(corr.pvalue)))
    return ResidualStructure(tuple(biases), tuple(trends), tests)
