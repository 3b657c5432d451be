"""The seed's study, reproduced: O1 against the error left after calibration (its section 4).

Borm, Yang & Lim calibrate random subsets of M = 60, 90 and 120 of 180 jig poses (one TCP
coordinate measured per pose) and plot O1 against the RMS residual position error over all 180
poses (their Figs. 3–5), then compare the residuals of a low-O1 and a high-O1 set (Figs. 6–7).
This module runs that experiment with the engine, and marks the product's own selection
(``core.selection.select_poses``, D-optimal) for each M on the same axes.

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
* **Predicted RMS** (``predicted_rms_mm``): the Cramér–Rao figure of CONVENTIONS.md for the
  subset's whitened rows, evaluated over all pool poses (``core.observability.predicted_rms_mm``).
* **O1**: the seed's eq. (16) on the subset's unwhitened E (mm and rad columns) over the
  parameters identifiable from the whole pool.

Estimators
----------
``estimator="calibrate"`` (the default) calls ``core.estimation.calibrate`` for every subset and
campaign, in a process pool of ``workers``, started at that campaign's all-pool estimate (the
least-squares optimum does not depend on the start; it saves iterations). ``"gauss-newton"`` is
a fast path for large runs (9 s instead of about a minute for the default run): one
Gauss–Newton step from the campaign's all-pool estimate θ*, ``θ_S = θ* + argmin_Δ ‖r*_S −
E*_S Δ‖`` with E* and r* the whitened Jacobian and residuals at θ* restricted to the subset's
rows. θ* is within noise of every subset's optimum, so the step's error is second order in that
distance; ``tests/app/test_study.py`` checks it against ``calibrate`` subset by subset (RMS
within 3 %).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import sys
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy.stats import spearmanr

from core.frames import rotation_error_rad, transform_from_frame
from core.identifiability import identify
from core.jacobian import error_propagation, pose_jacobian
from core.kinematics import forward_kinematics, tcp_positions
from core.measurements import Noise, check_kinds, row_layout
from core.observability import observability_indices, predicted_rms_mm
from core.robot import RobotModel, example_names, load_example

#: How a subset is calibrated (module docstring).
ESTIMATORS = ("gauss-newton", "calibrate")
#: The jig's measured coordinate cycles over the pool (CONVENTIONS.md kinds).
JIG_KINDS = ("x", "y", "z")


@dataclass(frozen=True)
class StudyConfig:
    """Options of one study run (defaults: the seed's design on a 6 × 30 jig pool).

    Attributes
    ----------
    sizes : subset sizes M.
    draws : random subsets per M.
    clusters, cluster_size, spread_deg : the pool (module docstring); degrees.
    noise_mm : σ of each jig reading, mm.
    repeats : independent measurement campaigns of the pool.
    seed : everything random derives from it.
    estimator : ``"gauss-newton"`` or ``"calibrate"`` (module docstring).
    workers : processes for ``estimator="calibrate"``.
    selection_method : ``method`` passed to ``select_poses``.
    selection_time_limit_s : ``time_limit_s`` passed to ``select_poses`` (None: no limit).
    """

    sizes: tuple[int, ...] = (60, 90, 120)
    draws: int = 500
    clusters: int = 6
    cluster_size: int = 30
    spread_deg: float = 10.0
    noise_mm: float = 0.02
    repeats: int = 3
    seed: int = 0
    estimator: str = "calibrate"
    workers: int = 2
    selection_method: str = "auto"
    selection_time_limit_s: float | None = 20.0

    def __post_init__(self) -> None:
        sizes = tuple(int(m) for m in self.sizes)
        object.__setattr__(self, "sizes", sizes)
        n_pool = self.clusters * self.cluster_size
        if not sizes or any(m < 1 or m > n_pool for m in sizes):
            raise ValueError(f"sizes: expected subset sizes in 1..{n_pool}, got {list(sizes)}")
        for name in ("draws", "clusters", "cluster_size", "repeats", "workers"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"{name}: expected a positive integer, got {getattr(self, name)}")
        if not (math.isfinite(self.spread_deg) and self.spread_deg > 0):
            raise ValueError(f"spread_deg: expected a positive angle, got {self.spread_deg}")
        if not (math.isfinite(self.noise_mm) and self.noise_mm > 0):
            raise ValueError(f"noise_mm: expected a positive length, got {self.noise_mm}")
        if self.estimator not in ESTIMATORS:
            raise ValueError(
                f"estimator: expected one of {list(ESTIMATORS)}, got {self.estimator!r}"
            )


@dataclass(frozen=True)
class PosePool:
    """Candidate poses as a jig's reach makes them.

    Attributes
    ----------
    q_deg : array, shape (N, n), joint readings, degrees, within the joint limits.
    kinds : array, shape (N,), the measured coordinate per pose (``x``, ``y``, ``z`` cycling).
    cluster : array, shape (N,), the cluster each pose belongs to.
    centres_deg : array, shape (clusters, n), the cluster centres, degrees.
    spread_deg : half-width of each cluster per joint, degrees.
    """

    q_deg: np.ndarray
    kinds: np.ndarray
    cluster: np.ndarray
    centres_deg: np.ndarray
    spread_deg: float

    @property
    def n_poses(self) -> int:
        """N."""
        return int(self.q_deg.shape[0])


def jig_pose_pool(
    model: RobotModel,
    clusters: int = 6,
    cluster_size: int = 30,
    spread_deg: float = 10.0,
    seed: int | None = None,
    rng: np.random.Generator | None = None,
) -> PosePool:
    """Clustered poses within the joint limits, jig coordinates cycling x, y, z.

    Each centre is uniform within ``[min + spread, max − spread]`` per joint (the whole range
    when the range is narrower than 2·spread), each pose uniform within ±``spread_deg`` of its
    centre, so every pose is within the limits.

    Returns
    -------
    PosePool with ``clusters · cluster_size`` poses, clusters consecutive.
    """
    rng = rng if rng is not None else np.random.default_rng(seed)
    limits = model.joint_limits_deg()
    lo, hi = limits[:, 0] + spread_deg, limits[:, 1] - spread_deg
    narrow = lo > hi
    lo = np.where(narrow, limits[:, 0], lo)
    hi = np.where(narrow, limits[:, 1], hi)
    centres = rng.uniform(lo, hi, size=(clusters, limits.shape[0]))
    offsets = rng.uniform(-spread_deg, spread_deg, size=(clusters, cluster_size, limits.shape[0]))
    q = np.clip(centres[:, None, :] + offsets, limits[:, 0], limits[:, 1]).reshape(-1, len(lo))
    n = q.shape[0]
    kinds = np.array(JIG_KINDS, dtype="<U8")[np.arange(n) % len(JIG_KINDS)]
    return PosePool(
        q_deg=q,
        kinds=kinds,
        cluster=np.repeat(np.arange(clusters), cluster_size),
        centres_deg=centres,
        spread_deg=float(spread_deg),
    )


# --------------------------------------------------------------------------------------------
# Residuals and the linearized fast path
# --------------------------------------------------------------------------------------------


def measurement_residuals(
    model: RobotModel, q_deg: np.ndarray, kinds: np.ndarray, values: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Measured minus modelled, row by row in the stacked-E layout (CONVENTIONS.md).

    Parameters
    ----------
    model : the robot model the residuals are taken against.
    q_deg : array, shape (N, n), joint readings, degrees.
    kinds : array, shape (N,), measurement kinds.
    values : array, shape (N, 6), interface units, NaN-padded (``MeasurementSet.values``).

    Returns
    -------
    residual : array (m,), mm for position rows, rad (δφ) for orientation rows.
    row_pose, row_component : arrays (m,), as ``ErrorPropagation``.
    """
    kinds = check_kinds(kinds, len(values))
    frames = forward_kinematics(model, q_deg)
    values = np.asarray(values, dtype=float)
    # Every kind's reading, spread to the 6 pose-error components (NaN where not measured).
    measured = np.full((len(values), 6), np.nan)
    single = np.isin(kinds, JIG_KINDS)
    comp = np.select([kinds == k for k in JIG_KINDS], [0, 1, 2], 0)
    measured[np.flatnonzero(single), comp[single]] = values[single, 0]
    measured[~single, 0:3] = values[~single, 0:3]
    full = measured.copy()
    full[:, 0:3] -= frames[:, 0:3, 3]
    pose = kinds == "pose"
    if np.any(pose):
        r_meas = transform_from_frame(values[pose])[:, :3, :3]
        full[pose, 3:6] = rotation_error_rad(r_meas, frames[pose, :3, :3])
    row_pose, row_comp = row_layout(kinds)
    return full[row_pose, row_comp], row_pose, row_comp


@dataclass(frozen=True)
class Linearization:
    """Whitened Jacobian and residuals of one measured pool at an estimate θ*.

    Attributes
    ----------
    model : the estimate θ* as a model.
    theta : array (L,), θ* in internal units (mm, rad), in ``parameters`` order.
    E_w : array (m, L), whitened error propagation at θ*.
    r_w : array (m,), whitened residuals (measured − model) at θ*.
    row_pose : array (m,), the pool pose of each row.
    """

    model: RobotModel
    parameters: tuple[str, ...]
    theta: np.ndarray
    E_w: np.ndarray
    r_w: np.ndarray
    row_pose: np.ndarray


def linearize(
    model: RobotModel,
    q_deg: np.ndarray,
    kinds: np.ndarray,
    values: np.ndarray,
    parameters: Sequence[str],
    noise: Noise,
) -> Linearization:
    """The whitened E and residuals of measurements ``values`` at ``model`` (seed eqs. 4–6)."""
    ep = error_propagation(model, q_deg, kinds, parameters, noise)
    r, row_pose, row_comp = measurement_residuals(model, q_deg, kinds, values)
    return Linearization(
        model=model,
        parameters=tuple(parameters),
        theta=model.parameter_vector(parameters),
        E_w=np.ascontiguousarray(ep.E),
        r_w=r / noise.row_sigma(row_comp),
        row_pose=row_pose,
    )


def gauss_newton_subset(lin: Linearization, subset: np.ndarray) -> RobotModel:
    """One Gauss–Newton step from θ* on the rows of ``subset`` (pool indices): the fast path.

    ``Δ = argmin ‖r*_S − E*_S Δ‖`` (whitened), the calibrated model is θ* + Δ.
    """
    rows = np.flatnonzero(np.isin(lin.row_pose, subset))
    delta = np.linalg.lstsq(lin.E_w[rows], lin.r_w[rows], rcond=None)[0]
    return lin.model.with_parameters(lin.parameters, lin.theta + delta)


def tcp_rms_mm(model: RobotModel, q_deg: np.ndarray, tcp_real_mm: np.ndarray) -> float:
    """``sqrt(mean_j |p_model(q_j) − p_real_j|²)``, mm: the study's actual RMS."""
    err = tcp_positions(model, q_deg) - tcp_real_mm
    return float(np.sqrt(np.mean(np.sum(err**2, axis=1))))


# --------------------------------------------------------------------------------------------
# Exact path: core.estimation.calibrate per subset, in a process pool
# --------------------------------------------------------------------------------------------

_WORKER: dict[str, Any] = {}


def _worker_init(state: dict[str, Any]) -> None:
    _WORKER.clear()
    _WORKER.update(state)


def _calibrate_subsets(tasks: list[tuple[int, np.ndarray]]) -> list[float]:
    """RMS after ``calibrate`` for (campaign, subset) tasks, from the worker's state."""
    from core.estimation import EstimationError, calibrate
    from core.measurement_set import MeasurementSet

    out = []
    q, kinds, noise = _WORKER["q"], _WORKER["kinds"], _WORKER["noise"]
    for campaign, subset in tasks:
        values = _WORKER["values"][campaign]
        meas = MeasurementSet(q_deg=q[subset], kinds=kinds[subset], values=values[subset])
        try:
            result = calibrate(
                _WORKER["starts"][campaign], meas, parameters=_WORKER["parameters"], noise=noise
            )
        except EstimationError:  # a subset that cannot identify the parameters: no figure
            out.append(math.nan)
            continue
        out.append(tcp_rms_mm(result.model, q, _WORKER["tcp_real"]))
    return out


# --------------------------------------------------------------------------------------------
# The study
# --------------------------------------------------------------------------------------------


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


def _subset_figures(
    E: np.ndarray,
    E_w: np.ndarray,
    row_pose: np.ndarray,
    J_eval: np.ndarray,
    subset: np.ndarray,
) -> tuple[float, float, float]:
    """(O1, logdet, predicted RMS mm) of one subset."""
    rows = np.flatnonzero(np.isin(row_pose, subset))
    idx = observability_indices(E[rows], len(subset))
    if not math.isfinite(idx.logdet):
        return idx.O1, idx.logdet, math.inf
    return idx.O1, idx.logdet, predicted_rms_mm(E_w[rows], J_eval)


def _random_subsets(n_pool: int, size: int, draws: int, rng: np.random.Generator) -> np.ndarray:
    """(draws, size) sorted subsets without replacement, each uniform."""
    keys = rng.random((draws, n_pool))
    return np.sort(np.argpartition(keys, size - 1, axis=1)[:, :size], axis=1)


def run_study(
    nominal: RobotModel,
    real: RobotModel,
    config: StudyConfig | None = None,
    progress: bool = True,
    robot_name: str | None = None,
) -> StudyResult:
    """Run the seed's study (module docstring) and return every figure.

    Parameters
    ----------
    nominal : the model the calibration starts from and the selection plans with.
    real : the robot that "is" (simulated measurements come from it), same structure.
    config : options (defaults: :class:`StudyConfig`).
    progress : show a tqdm bar on stderr.
    """
    from tqdm import tqdm

    from core.estimation import calibrate
    from core.selection import select_poses
    from core.simulation import simulate_measurements

    t0 = time.perf_counter()
    config = config or StudyConfig()
    rng = np.random.default_rng(config.seed)
    warnings: list[str] = []
    noise = Noise(position_mm=config.noise_mm)
    pool = jig_pose_pool(nominal, config.clusters, config.cluster_size, config.spread_deg, rng=rng)
    q, kinds, n_pool = pool.q_deg, pool.kinds, pool.n_poses

    full = error_propagation(nominal, q, kinds)
    ident = identify(full.E, full.parameters)
    parameters = ident.identifiable
    ep = error_propagation(nominal, q, kinds, parameters)
    E = np.ascontiguousarray(ep.E)
    E_w = E / noise.row_sigma(ep.row_component)[:, None]
    J_eval, _ = pose_jacobian(nominal, q, parameters, orientation=False)
    tcp_real = tcp_positions(real, q)

    # The measurement campaigns and each one's all-pool estimate θ*.
    campaign_seeds = rng.integers(0, 2**63 - 1, size=config.repeats)
    measured = [
        simulate_measurements(real, q, kinds, noise=noise, seed=int(s)) for s in campaign_seeds
    ]
    fits = [calibrate(nominal, m, parameters=parameters, noise=noise) for m in measured]
    for i, fit in enumerate(fits):
        if not fit.converged:
            warnings.append(f"campaign {i}: the all-pool calibration did not converge")
    lins = [
        linearize(fit.model, q, kinds, m.values, parameters, noise)
        for fit, m in zip(fits, measured, strict=True)
    ]

    n_fits = len(config.sizes) * (config.draws + 1) * config.repeats
    bar = tqdm(total=n_fits, desc="study", unit="fit", disable=not progress, file=sys.stderr)
    executor = None
    if config.estimator == "calibrate":
        state = {
            "q": q,
            "kinds": kinds,
            "noise": noise,
            "values": [m.values for m in measured],
            "starts": [fit.model for fit in fits],
            "parameters": parameters,
            "tcp_real": tcp_real,
        }
        executor = ProcessPoolExecutor(
            max_workers=config.workers, initializer=_worker_init, initargs=(state,)
        )

    def actual_rms(subsets: np.ndarray) -> np.ndarray:
        """(K, R) actual RMS per subset and campaign."""
        out = np.empty((len(subsets), config.repeats))
        if executor is not None:
            tasks = [(r, s) for s in subsets for r in range(config.repeats)]
            chunk = max(1, min(60, len(tasks) // (4 * config.workers)))
            batches = [tasks[i : i + chunk] for i in range(0, len(tasks), chunk)]
            flat: list[float] = []
            for res in executor.map(_calibrate_subsets, batches):
                flat.extend(res)
                bar.update(len(res))
            out[:] = np.array(flat).reshape(len(subsets), config.repeats)
        else:
            for k, s in enumerate(subsets):
                for r, lin in enumerate(lins):
                    out[k, r] = tcp_rms_mm(gauss_newton_subset(lin, s), q, tcp_real)
                bar.update(config.repeats)
        return out

    def errors_of(subset: np.ndarray) -> np.ndarray:
        """Per pose and campaign |p_cal − p_real| (R·N,), mm."""
        out = []
        for r in range(config.repeats):
            if config.estimator == "calibrate":
                meas = measured[r].subset(subset)
                model = calibrate(fits[r].model, meas, parameters=parameters, noise=noise).model
            else:
                model = gauss_newton_subset(lins[r], subset)
            out.append(np.linalg.norm(tcp_positions(model, q) - tcp_real, axis=1))
        return np.concatenate(out)

    def metrics(subsets: np.ndarray) -> SubsetMetrics:
        figs = np.array([_subset_figures(E, E_w, ep.row_pose, J_eval, s) for s in subsets])
        rms = actual_rms(subsets)
        rms[~np.isfinite(figs[:, 1])] = np.nan  # rank-deficient subsets have no figure
        return SubsetMetrics(
            poses=subsets,
            o1=figs[:, 0],
            logdet=figs[:, 1],
            predicted_rms_mm=figs[:, 2],
            rms_mm=np.sqrt(np.mean(rms**2, axis=1)),
            rms_first_mm=rms[:, 0],
        )

    results = []
    try:
        for size in config.sizes:
            subsets = _random_subsets(n_pool, size, config.draws, rng)
            rand = metrics(subsets)
            bar.set_postfix_str(f"selecting {size} poses")
            sel = select_poses(
                nominal,
                q,
                kinds,
                size,
                criterion="D",
                method=config.selection_method,
                parameters=parameters,
                noise=noise,
                time_limit_s=config.selection_time_limit_s,
                seed=config.seed,
            )
            bar.set_postfix_str("")
            chosen = np.sort(np.asarray(sel.selected, dtype=int))[None, :]
            selected = metrics(chosen)
            bound = sel.bound
            selection = {
                "method": sel.method,
                "status": sel.status,
                "time_limited": bool(sel.time_limited),
                "elapsed_s": float(sel.elapsed_s),
                "logdet": float(sel.logdet),
                "bound": _jsonable(bound),
                "warnings": list(sel.warnings),
            }
            finite = np.isfinite(rand.o1) & (rand.o1 > 0)
            if not np.all(finite):
                warnings.append(
                    f"M={size}: {int((~finite).sum())} random subsets cannot identify every "
                    "parameter (O1 = 0); they are left out of the statistics"
                )
            order = np.flatnonzero(finite)[np.argsort(rand.o1[finite])]
            results.append(
                SizeResult(
                    size=size,
                    random=rand,
                    selected=selected,
                    selection=selection,
                    low_errors_mm=errors_of(rand.poses[order[0]]),
                    high_errors_mm=errors_of(rand.poses[order[-1]]),
                    selected_errors_mm=errors_of(chosen[0]),
                )
            )
    finally:
        bar.close()
        if executor is not None:
            executor.shutdown()

    return StudyResult(
        robot=robot_name or nominal.name,
        config=config,
        pool=pool,
        parameters=tuple(parameters),
        unidentifiable=tuple(ident.unidentifiable),
        pool_o1=float(observability_indices(E, n_pool).O1),
        pool_predicted_rms_mm=float(predicted_rms_mm(E_w, J_eval)),
        pool_rms_mm=float(np.sqrt(np.mean([tcp_rms_mm(f.model, q, tcp_real) ** 2 for f in fits]))),
        nominal_rms_mm=tcp_rms_mm(nominal, q, tcp_real),
        sizes=tuple(results),
        elapsed_s=time.perf_counter() - t0,
        warnings=tuple(warnings),
    )


def _jsonable(value: Any) -> Any:
    """Dataclasses, numpy scalars and arrays as plain JSON values (non-finite → None)."""
    if value is None or isinstance(value, (str, bool)):
        return value
    if hasattr(value, "__dataclass_fields__"):
        return {k: _jsonable(getattr(value, k)) for k in value.__dataclass_fields__}
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple, np.ndarray)):
        return [_jsonable(v) for v in np.asarray(value, dtype=object).tolist()]
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(float(value)) else None
    return str(value)


def _spearman(a: np.ndarray, b: np.ndarray) -> float | None:
    ok = np.isfinite(a) & np.isfinite(b)
    if ok.sum() < 3:
        return None
    return float(spearmanr(a[ok], b[ok]).statistic)


def study_summary(result: StudyResult) -> dict[str, Any]:
    """The summary JSON (see the module docstring for each measure)."""
    per_size = []
    for sr in result.sizes:
        r = sr.random
        ok = np.isfinite(r.o1) & (r.o1 > 0)
        order = np.flatnonzero(ok)[np.argsort(r.o1[ok])]
        n_dec = max(1, len(order) // 10)
        bottom, top = order[:n_dec], order[-n_dec:]
        sel_o1 = float(sr.selected.o1[0])
        sel_pred = float(sr.selected.predicted_rms_mm[0])
        best_o1 = float(r.o1[ok].max())
        pred_p10 = float(np.percentile(r.predicted_rms_mm[ok], 10))
        entry = {
            "M": sr.size,
            "draws": int(len(r.o1)),
            "o1_min": float(r.o1[ok].min()),
            "o1_median": float(np.median(r.o1[ok])),
            "o1_max": best_o1,
            "spearman_o1_rms": _spearman(r.o1[ok], r.rms_mm[ok]),
            "spearman_o1_rms_first_campaign": _spearman(r.o1[ok], r.rms_first_mm[ok]),
            "spearman_o1_predicted_rms": _spearman(r.o1[ok], r.predicted_rms_mm[ok]),
            "top_decile_o1_median_rms_mm": float(np.median(r.rms_mm[top])),
            "bottom_decile_o1_median_rms_mm": float(np.median(r.rms_mm[bottom])),
            "top_decile_o1_median_predicted_rms_mm": float(np.median(r.predicted_rms_mm[top])),
            "bottom_decile_o1_median_predicted_rms_mm": float(
                np.median(r.predicted_rms_mm[bottom])
            ),
            "random_median_rms_mm": float(np.median(r.rms_mm[ok])),
            "random_best_o1": best_o1,
            "random_predicted_rms_p10_mm": pred_p10,
            "random_predicted_rms_min_mm": float(r.predicted_rms_mm[ok].min()),
            "random_rms_p10_mm": float(np.percentile(r.rms_mm[ok], 10)),
            "selected": {
                "poses": [int(i) for i in sr.selected.poses[0]],
                "o1": sel_o1,
                "logdet": float(sr.selected.logdet[0]),
                "rms_mm": float(sr.selected.rms_mm[0]),
                "rms_first_mm": float(sr.selected.rms_first_mm[0]),
                "predicted_rms_mm": sel_pred,
                **_jsonable(sr.selection),
            },
        }
        entry["checks"] = {
            "spearman_o1_rms_negative": (entry["spearman_o1_rms"] or 0.0) < 0,
            "spearman_o1_predicted_le_-0.8": (entry["spearman_o1_predicted_rms"] or 0.0) <= -0.8,
            "top_decile_rms_below_bottom": entry["top_decile_o1_median_rms_mm"]
            < entry["bottom_decile_o1_median_rms_mm"],
            "selected_o1_at_least_best_random": sel_o1 >= best_o1,
            "selected_predicted_below_best_random_decile": sel_pred < pred_p10,
        }
        per_size.append(entry)
    c = result.config
    return {
        "robot": result.robot,
        "config": _jsonable(c),
        "pool": {
            "poses": result.pool.n_poses,
            "clusters": c.clusters,
            "cluster_size": c.cluster_size,
            "spread_deg": c.spread_deg,
            "kinds": "x, y, z cycling (one jig coordinate per pose)",
            "o1_all_poses": result.pool_o1,
            "predicted_rms_all_poses_mm": result.pool_predicted_rms_mm,
            "rms_all_poses_mm": result.pool_rms_mm,
            "nominal_rms_mm": result.nominal_rms_mm,
        },
        "parameters": list(result.parameters),
        "unidentifiable": list(result.unidentifiable),
        "rms_definition": (
            "sqrt(mean over all pool poses of |p_calibrated(q) - p_real(q)|^2), mm (Euclidean "
            "TCP position error against the real robot, noise-free); rms_mm is the root mean "
            f"square over {c.repeats} independent measurement campaigns of the pool, "
            "rms_first_mm the first campaign only"
        ),
        "predicted_rms_definition": (
            "Cramer-Rao: sqrt(mean_j trace(J_j C J_j^T)), C = (E_w^T E_w)^-1 of the subset's "
            "whitened rows at the nominal model, j over all pool poses"
        ),
        "sizes": per_size,
        "all_checks_pass": all(all(e["checks"].values()) for e in per_size),
        "elapsed_s": result.elapsed_s,
        "warnings": list(result.warnings),
    }


# --------------------------------------------------------------------------------------------
# Outputs
# --------------------------------------------------------------------------------------------

CSV_COLUMNS = (
    "M",
    "source",
    "draw",
    "o1",
    "logdet",
    "predicted_rms_mm",
    "rms_mm",
    "rms_first_mm",
    "poses",
)


def write_outputs(result: StudyResult, folder: str | os.PathLike[str]) -> dict[str, Path]:
    """Write the figures (PNG), the raw numbers (CSV) and the summary (JSON) into ``folder``.

    Returns
    -------
    dict name → path: ``o1_vs_rms``, ``residual_histograms``, ``subsets_csv``, ``summary_json``.
    """
    from app import plots

    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    paths = {
        "o1_vs_rms": out / "o1_vs_rms.png",
        "residual_histograms": out / "residual_histograms.png",
        "subsets_csv": out / "subsets.csv",
        "summary_json": out / "summary.json",
    }
    summary = result.summary()
    fig = plots.figure_o1_vs_rms(
        sizes=[sr.size for sr in result.sizes],
        o1=[sr.random.o1 for sr in result.sizes],
        rms_mm=[sr.random.rms_mm for sr in result.sizes],
        predicted_rms_mm=[sr.random.predicted_rms_mm for sr in result.sizes],
        selected_o1=[float(sr.selected.o1[0]) for sr in result.sizes],
        selected_rms_mm=[float(sr.selected.rms_mm[0]) for sr in result.sizes],
        selected_predicted_rms_mm=[float(sr.selected.predicted_rms_mm[0]) for sr in result.sizes],
        spearman=[(e["spearman_o1_rms"], e["spearman_o1_predicted_rms"]) for e in summary["sizes"]],
        title=(
            f"{result.robot}: O1 against the RMS TCP error over all {result.pool.n_poses} poses "
            f"(actual: over {result.config.repeats} measurement campaigns; predicted: Cramér–Rao)"
        ),
    )
    plots.save_png(fig, paths["o1_vs_rms"])
    fig = plots.figure_residual_histograms(
        sizes=[sr.size for sr in result.sizes],
        low_errors_mm=[sr.low_errors_mm for sr in result.sizes],
        high_errors_mm=[sr.high_errors_mm for sr in result.sizes],
        low_o1=[
            float(np.nanmin(np.where(sr.random.o1 > 0, sr.random.o1, np.nan)))
            for sr in result.sizes
        ],
        high_o1=[float(np.nanmax(sr.random.o1)) for sr in result.sizes],
        selected_errors_mm=[sr.selected_errors_mm for sr in result.sizes],
        selected_o1=[float(sr.selected.o1[0]) for sr in result.sizes],
        ylabel=f"poses × {result.config.repeats} campaigns",
    )
    plots.save_png(fig, paths["residual_histograms"])
    with open(paths["subsets_csv"], "w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(CSV_COLUMNS)
        for sr in result.sizes:
            for source, m in (("random", sr.random), ("selected", sr.selected)):
                for k in range(len(m.o1)):
                    writer.writerow(
                        [
                            sr.size,
                            source,
                            k,
                            f"{m.o1[k]:.6g}",
                            f"{m.logdet[k]:.6g}",
                            f"{m.predicted_rms_mm[k]:.6g}",
                            f"{m.rms_mm[k]:.6g}",
                            f"{m.rms_first_mm[k]:.6g}",
                            " ".join(str(int(i)) for i in m.poses[k]),
                        ]
                    )
    with open(paths["summary_json"], "w") as fh:
        json.dump(summary, fh, indent=2)
        fh.write("\n")
    return paths


# --------------------------------------------------------------------------------------------
# Command line
# --------------------------------------------------------------------------------------------


#: ``--robot stored:<id>`` / ``--real stored:<id>``: a robot stored in the service.
STORED_PREFIX = "stored:"


def _stored_robot(robot_id: str, database_url: str | None) -> RobotModel:
    """A robot of the service's store (``POST /v1/robots``, or a calibrated model's
    ``robot_id``), read from ``database_url`` (default: the service's own setting)."""
    from sqlalchemy.engine import make_url

    from app.db import Store

    if database_url is None:
        from app.settings import Settings

        database_url = Settings.from_env().database_url
    url = make_url(database_url)
    if url.get_backend_name() == "sqlite" and url.database not in (None, "", ":memory:"):
        if not Path(url.database).is_file():  # never create an empty store by reading one
            raise ValueError(f"robot: no service store at {url.database}")
    store = Store.open(database_url)
    try:
        stored = store.get_robot(robot_id)
    finally:
        store.close()
    if stored is None:
        raise ValueError(f"robot: no robot with id {robot_id!r} in the store")
    return RobotModel.from_dict(stored["robot"])


def _load_model(spec: str, variant: str, database_url: str | None = None) -> RobotModel:
    """An example name (``seed``, ...) with ``variant``; ``stored:<id>``, a robot of the
    service's store; or a JSON file: a Robot, or ``{"nominal": Robot, "real": Robot}``."""
    if spec in example_names():
        return load_example(spec, variant)
    if spec.startswith(STORED_PREFIX):
        return _stored_robot(spec[len(STORED_PREFIX) :], database_url)
    path = Path(spec)
    if not path.is_file():
        raise ValueError(
            f"robot: {spec!r} is neither an example ({', '.join(example_names())}), "
            f"nor {STORED_PREFIX}<id>, nor a JSON file"
        )
    data = json.loads(path.read_text())
    if isinstance(data, dict) and "nominal" in data and "real" in data:
        data = data[variant]
    return RobotModel.from_dict(data)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``observa study`` (and ``python3 -m app.study``)."""
    d = StudyConfig()
    parser.add_argument(
        "--robot",
        default="seed",
        help="nominal model: an example name (seed, puma560, ur10), stored:<id> (a robot in the "
        'service\'s store), a Robot JSON file, or a JSON file {"nominal": Robot, "real": Robot} '
        "(default: seed)",
    )
    parser.add_argument(
        "--real",
        default=None,
        help="the real robot the measurements come from: an example name, stored:<id> (e.g. "
        "the calibrated model a calibration stored) or a Robot JSON file (default: the "
        "example's 'real' variant, or the file's \"real\" entry)",
    )
    parser.add_argument(
        "--database-url",
        default=None,
        help="the service's store for stored:<id> (default: OBSERVA_DATABASE_URL or the "
        "service's default SQLite file)",
    )
    parser.add_argument("--out", default="study-out", help="output folder (default: study-out)")
    parser.add_argument(
        "--sizes", type=int, nargs="+", default=list(d.sizes), help="subset sizes M"
    )
    parser.add_argument("--draws", type=int, default=d.draws, help="random subsets per M")
    parser.add_argument("--clusters", type=int, default=d.clusters, help="pose clusters")
    parser.add_argument(
        "--cluster-size", type=int, default=d.cluster_size, help="poses per cluster"
    )
    parser.add_argument(
        "--spread-deg", type=float, default=d.spread_deg, help="cluster half-width per joint, deg"
    )
    parser.add_argument(
        "--noise-mm", type=float, default=d.noise_mm, help="σ of each jig reading, mm"
    )
    parser.add_argument(
        "--repeats", type=int, default=d.repeats, help="independent measurement campaigns"
    )
    parser.add_argument("--seed", type=int, default=d.seed, help="random seed")
    parser.add_argument(
        "--estimator",
        choices=ESTIMATORS,
        default=d.estimator,
        help="per-subset calibration: one Gauss-Newton step from the all-pool estimate "
        "(fast) or core.estimation.calibrate for every subset (exact)",
    )
    parser.add_argument(
        "--workers", type=int, default=d.workers, help="processes for --estimator calibrate"
    )
    parser.add_argument(
        "--selection-method", default=d.selection_method, help="select_poses method"
    )
    parser.add_argument(
        "--selection-time-limit",
        type=float,
        default=d.selection_time_limit_s,
        help="select_poses time limit per M, s",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    """Run the study from parsed arguments; print where the outputs are. Exit code."""
    try:
        nominal = _load_model(args.robot, "nominal", args.database_url)
        if args.real is not None:
            real = _load_model(args.real, "real", args.database_url)
        elif args.robot in example_names() or _is_pair_file(args.robot):
            real = _load_model(args.robot, "real")
        else:
            raise ValueError(
                "real: a single Robot (JSON file or stored) needs --real, the robot the "
                "measurements come from (e.g. stored:<robot_id of a calibration>)"
            )
        config = StudyConfig(
            sizes=tuple(args.sizes),
            draws=args.draws,
            clusters=args.clusters,
            cluster_size=args.cluster_size,
            spread_deg=args.spread_deg,
            noise_mm=args.noise_mm,
            repeats=args.repeats,
            seed=args.seed,
            estimator=args.estimator,
            workers=args.workers,
            selection_method=args.selection_method,
            selection_time_limit_s=args.selection_time_limit,
        )
    except (ValueError, OSError) as exc:
        print(f"observa study: {exc}", file=sys.stderr)
        return 2
    name = args.robot if args.robot in example_names() else nominal.name
    try:
        result = run_study(nominal, real, config, progress=not args.no_progress, robot_name=name)
    except ValueError as exc:  # the engine's input errors (e.g. M below the parameter count)
        print(f"observa study: {exc}", file=sys.stderr)
        return 2
    paths = write_outputs(result, args.out)
    summary = result.summary()
    _print_summary(summary, paths, sys.stdout.write)
    failed = failed_checks(summary)
    if failed:
        print(f"observa study: {len(failed)} check(s) failed: {'; '.join(failed)}", file=sys.stderr)
        return 1
    return 0


def failed_checks(summary: dict[str, Any]) -> list[str]:
    """``"M=<m>: <check>"`` for every check of the summary that did not pass."""
    sizes = summary["sizes"]
    return [f"M={e['M']}: {name}" for e in sizes for name, ok in e["checks"].items() if not ok]


def _is_pair_file(spec: str) -> bool:
    path = Path(spec)
    if not path.is_file():
        return False
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return False
    return isinstance(data, dict) and "nominal" in data and "real" in data


def _print_summary(
    summary: dict[str, Any], paths: dict[str, Path], write: Callable[[str], Any]
) -> None:
    pool = summary["pool"]
    write(
        f"{summary['robot']}: {pool['poses']} poses, O1(all) = {pool['o1_all_poses']:.4g}, "
        f"RMS with all poses {pool['rms_all_poses_mm']:.4f} mm "
        f"(nominal {pool['nominal_rms_mm']:.3f} mm)\n"
    )
    write(
        "   M  Spearman(O1,RMS)  Spearman(O1,pred)  top-decile RMS  bottom-decile RMS  "
        "best random O1  selected O1  selected RMS  selected pred\n"
    )
    for e in summary["sizes"]:
        s = e["selected"]
        write(
            f"{e['M']:4d}  {e['spearman_o1_rms']:16.3f}  {e['spearman_o1_predicted_rms']:17.3f}  "
            f"{e['top_decile_o1_median_rms_mm']:14.4f}  {e['bottom_decile_o1_median_rms_mm']:17.4f}"
            f"  {e['random_best_o1']:14.4f}  {s['o1']:11.4f}  {s['rms_mm']:12.4f}  "
            f"{s['predicted_rms_mm']:13.4f}\n"
        )
    write(f"checks {'pass' if summary['all_checks_pass'] else 'FAIL'}; ")
    write(f"elapsed {summary['elapsed_s']:.1f} s; outputs: {', '.join(map(str, paths.values()))}\n")


def main(argv: Sequence[str] | None = None) -> int:
    """``python3 -m app.study``."""
    from app.cli import DefaultsHelpFormatter

    parser = argparse.ArgumentParser(
        prog="observa study",
        description=__doc__.split("\n")[0],
        formatter_class=DefaultsHelpFormatter,
    )
    add_arguments(parser)
    return run(parser.parse_args(argv))


if __name__ == "__main__":
    raise SystemExit(main())
