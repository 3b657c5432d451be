"""What one study run produced: figures per subset, per subset size, and for the whole run."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from app.study.design import PosePool, StudyConfig
from app.study.summary import study_summary


@dataclass(frozen=True)
class SubsetMetrics:
    """Figures of a set of subsets of one size M (arrays over the subsets).

    Attributes
    ----------
    poses : array (K, M), pool indices, sorted per subset.
    o1 : array (K,), seed eq. (16).
    logdet : array (K,), ln det(EᵀE) (unwhitened).
    predicted_rms_mm : array (K,), Cramér–Rao RMS over the pool, mm.
    rms_mm : array (K,), actual RMS, root mean square over the campaigns, mm.
    rms_first_mm : array (K,), actual RMS of the first campaign, mm.
    """

    poses: np.ndarray
    o1: np.ndarray
    logdet: np.ndarray
    predicted_rms_mm: np.ndarray
    rms_mm: np.ndarray
    rms_first_mm: np.ndarray


@dataclass(frozen=True)
class SizeResult:
    """The study at one subset size M.

    Attributes
    ----------
    random : the random subsets.
    selected : the product's selection (K = 1).
    selection : how it was reached: method, status, logdet bound, D-efficiency, elapsed_s, ...
    low_errors_mm, high_errors_mm : arrays (R·N,), |p_cal − p_real| at every pool pose after
        each campaign's calibration, of the lowest- and the highest-O1 random subset.
    selected_errors_mm : array (R·N,), the same for the selected set.
    """

    size: int
    random: SubsetMetrics
    selected: SubsetMetrics
    selection: dict[str, Any]
    low_errors_mm: np.ndarray
    high_errors_mm: np.ndarray
    selected_errors_mm: np.ndarray


@dataclass(frozen=True)
class StudyResult:
    """Everything one run produced (``summary()`` is the JSON; ``write_outputs`` the files)."""

    robot: str
    config: StudyConfig
    pool: PosePool
    parameters: tuple[str, ...]
    unidentifiable: tuple[str, ...]
    pool_o1: float
    pool_predicted_rms_mm: float
    pool_rms_mm: float
    nominal_rms_mm: float
    sizes: tuple[SizeResult, ...]
    elapsed_s: float
    warnings: tuple[str, ...] = field(default_factory=tuple)

    def summary(self) -> dict[str, Any]:
        """Per M: Spearman correlations, decile medians, best random and selected figures."""
        return study_summary(self)
