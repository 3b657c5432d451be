"""The seed's study, reproduced: O1 against the error left after calibration (its section 4).

Borm, Yang & Lim calibrate random subsets of M = 60, 90 and 120 of 180 jig poses (one TCP
coordinate measured per pose) and plot O1 against the RMS residual position error over all 180
poses (their Figs. 3–5), then compare the residuals of a low-O1 and a high-O1 set (Figs. 6–7).
This package runs that experiment with the engine, and marks the product's own selection
(``core.selection.select_poses``, D-optimal) for each M on the same axes.

Modules: :mod:`~app.study.design` (options, the pose pool, random subsets),
:mod:`~app.study.experiment` (the run), :mod:`~app.study.results` (what it produced),
:mod:`~app.study.summary` (the statistics), :mod:`~app.study.outputs` (figures, CSV, JSON),
:mod:`~app.study.cli` (``observa study``; ``python3 -m app.study``).

What is measured, exactly
-------------------------
* **Pool**: ``clusters`` groups of ``cluster_size`` poses, each joint uniform within
  ±``spread_deg`` of a centre drawn uniformly within the joint limits (a jig is reached only from
  a few regions of the workspace); the jig's coordinate cycles x, y, z over the pool.
* **Campaigns**: the pool is "measured" ``repeats`` times from the real robot with independent
  noise (``core.simulation.simulate_measurements``, σ = ``noise_mm``). A subset's measurements are
  that subset's rows of a campaign — as in the seed, subsets share one measured pool.
* **Actual RMS** (``rms_mm``): for each campaign, the subset is calibrated; the error is the
  Euclidean distance between the calibrated model's TCP and the real robot's TCP at every pool
  pose (noise-free), ``rms = sqrt(mean_j |p_cal(q_j) − p_real(q_j)|²)``; ``rms_mm`` is the root
  mean square of that over the campaigns, ``rms_first_mm`` the first campaign alone (the seed's
  single experiment).
* **Predicted RMS** (``predicted_rms_mm``): the Cramér–Rao figure of docs/conventions.md for the
  subset's whitened rows, evaluated over all pool poses (``core.observability.predicted_rms_mm``).
* **O1**: the seed's eq. (16) on the subset's unwhitened E (mm and rad columns) over the
  parameters identifiable from the whole pool.

Estimators
----------
``estimator="calibrate"`` (the default) calls ``core.estimation.calibrate`` for every subset and
campaign, in a process pool of ``workers``, started at that campaign's all-pool estimate (the
least-squares optimum does not depend on the start; it saves iterations). ``"gauss-newton"`` is
a fast path for large runs (9 s instead of about a minute for the default run): one
Gauss–Newton step from the campaign's all-pool estimate θ* (:mod:`core.linearized`),
``θ_S = θ* + argmin_Δ ‖r*_S + E*_S Δ‖`` with E* and r* (model − measured) the whitened Jacobian
and residuals at θ* restricted to the subset's rows. θ* is within noise of every subset's
optimum, so the step's error is second order in that distance; ``tests/app/test_study.py`` and
``tests/core/test_linearized.py`` check it against ``calibrate`` subset by subset (RMS within
3 %).
"""

from __future__ import annotations

from app.study.cli import STORED_PREFIX, add_arguments, main, run
from app.study.design import (
    ESTIMATORS,
    JIG_KINDS,
    PosePool,
    StudyConfig,
    jig_pose_pool,
    random_subsets,
)
from app.study.experiment import run_study, subset_figures, tcp_rms_mm
from app.study.outputs import CSV_COLUMNS, write_outputs
from app.study.results import SizeResult, StudyResult, SubsetMetrics
from app.study.summary import study_summary
from core.linearized import Linearization, gauss_newton_subset, linearize

# The names the tests have always used for two helpers.
_random_subsets = random_subsets
_subset_figures = subset_figures

__all__ = [
    "CSV_COLUMNS",
    "ESTIMATORS",
    "JIG_KINDS",
    "STORED_PREFIX",
    "Linearization",
    "PosePool",
    "SizeResult",
    "StudyConfig",
    "StudyResult",
    "SubsetMetrics",
    "add_arguments",
    "gauss_newton_subset",
    "jig_pose_pool",
    "linearize",
    "main",
    "random_subsets",
    "run",
    "run_study",
    "study_summary",
    "subset_figures",
    "tcp_rms_mm",
    "write_outputs",
]
