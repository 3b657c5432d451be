"""The study's runner: measure the pool, calibrate every subset, evaluate it against the truth.

``run_study`` measures the pool ``repeats`` times from the real robot, fits each campaign on the
whole pool (θ*), then for each subset size M draws the random subsets, asks the product for its
own selection, and computes every subset's O1, predicted and actual RMS (``app.study``
docstring). Subsets are calibrated either by one Gauss–Newton step from θ*
(:func:`core.linearized.calibrate_subsets`) or by :func:`core.estimation.calibrate` each, in a
process pool.
"""

from __future__ import annotations

import math
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from typing import Any

import numpy as np

from app.study.design import PosePool, StudyConfig, jig_pose_pool, random_subsets
from app.study.results import SizeResult, StudyResult, SubsetMetrics
from app.study.summary import jsonable
from core.identifiability import identify
from core.jacobian import error_propagation, pose_jacobian
from core.kinematics import tcp_positions
from core.linearized import Linearization, calibrate_subsets, linearize
from core.measurement_set import MeasurementSet
from core.measurements import Noise
from core.observability import observability_indices, predicted_rms_mm
from core.robot import RobotModel

#: The seed's experiment is least squares under Gaussian noise (the linearized fast path is
#: its Gauss–Newton step), not the service's robust default.
LOSS = "none"

#: Largest batch of (campaign, subset) fits sent to a worker process at once.
MAX_TASKS_PER_BATCH = 60
#: Batches per worker process at least (smaller batches keep the progress bar moving).
BATCHES_PER_WORKER = 4


def tcp_rms_mm(model: RobotModel, q_deg: np.ndarray, tcp_real_mm: np.ndarray) -> float:
    """``sqrt(mean_j |p_model(q_j) − p_real_j|²)``, mm: the study's actual RMS."""
    err = tcp_positions(model, q_deg) - tcp_real_mm
    return float(np.sqrt(np.mean(np.sum(err**2, axis=1))))


# Exact path: core.estimation.calibrate per subset, in a process pool. Each worker holds the
# pool's measurements once (set by the initializer) and receives only (campaign, subset) tasks.
_WORKER: dict[str, Any] = {}


def _worker_init(state: dict[str, Any]) -> None:
    _WORKER.clear()
    _WORKER.update(state)


def _calibrate_subsets(tasks: list[tuple[int, np.ndarray]]) -> list[float]:
    """RMS after ``calibrate`` for (campaign, subset) tasks, from the worker's state."""
    from core.estimation import EstimationError, calibrate

    out = []
    q, kinds, noise = _WORKER["q"], _WORKER["kinds"], _WORKER["noise"]
    for campaign, subset in tasks:
        values = _WORKER["values"][campaign]
        meas = MeasurementSet(q_deg=q[subset], kinds=kinds[subset], values=values[subset])
        try:
            result = calibrate(
                _WORKER["starts"][campaign],
                meas,
                parameters=_WORKER["parameters"],
                noise=noise,
                robust=LOSS,
                assess=False,  # figures only: no verdict needed per subset
            )
        except EstimationError:  # a subset that cannot identify the parameters: no figure
            out.append(math.nan)
            continue
        out.append(tcp_rms_mm(result.model, q, _WORKER["tcp_real"]))
    return out


def subset_figures(
    E: np.ndarray,
    E_w: np.ndarray,
    row_pose: np.ndarray,
    J_eval: np.ndarray,
    subset: np.ndarray,
) -> tuple[float, float, float]:
    """(O1, logdet, predicted RMS mm) of one subset: E's rows of its poses (unwhitened for O1
    and logdet, whitened for the Cramér–Rao RMS over the evaluation Jacobians ``J_eval``)."""
    rows = np.flatnonzero(np.isin(row_pose, subset))
    idx = observability_indices(E[rows], len(subset))
    if not math.isfinite(idx.logdet):
        return idx.O1, idx.logdet, math.inf
    return idx.O1, idx.logdet, predicted_rms_mm(E_w[rows], J_eval)


class _Experiment:
    """One run's fixed state (pool, campaigns, their fits) and how subsets are evaluated."""

    def __init__(
        self, nominal: RobotModel, real: RobotModel, config: StudyConfig, bar: Any
    ) -> None:
        from core.estimation import calibrate
        from core.simulation import simulate_measurements

        self.config = config
        self.bar = bar  # tqdm progress, one step per (subset, campaign) fit
        self.rng = np.random.default_rng(config.seed)
        self.warnings: list[str] = []
        self.noise = Noise(position_mm=config.noise_mm)
        c = config
        self.pool: PosePool = jig_pose_pool(
            nominal, c.clusters, c.cluster_size, c.spread_deg, rng=self.rng
        )
        q, kinds = self.pool.q_deg, self.pool.kinds
        full = error_propagation(nominal, q, kinds)
        self.ident = identify(full.E, full.parameters)
        self.parameters = list(self.ident.identifiable)
        ep = error_propagation(nominal, q, kinds, self.parameters)
        self.E = np.ascontiguousarray(ep.E)
        self.E_w = self.E / self.noise.row_sigma(ep.row_component)[:, None]
        self.row_pose = ep.row_pose
        self.J_eval, _ = pose_jacobian(nominal, q, self.parameters, orientation=False)
        self.tcp_real = tcp_positions(real, q)
        # The measurement campaigns and each one's all-pool estimate θ*.
        campaign_seeds = self.rng.integers(0, 2**63 - 1, size=c.repeats)
        self.measured = [
            simulate_measurements(real, q, kinds, noise=self.noise, seed=int(s))
            for s in campaign_seeds
        ]
        self.fits = [
            calibrate(
                nominal,
                m,
                parameters=self.parameters,
                noise=self.noise,
                robust=LOSS,
                assess=False,
            )
            for m in self.measured
        ]
        for i, fit in enumerate(self.fits):
            if not fit.converged:
                self.warnings.append(f"campaign {i}: the all-pool calibration did not converge")
        self.lins: list[Linearization] = [
            linearize(fit.model, m, self.parameters, self.noise)
            for fit, m in zip(self.fits, self.measured, strict=True)
        ]
        self.executor: ProcessPoolExecutor | None = None
        if c.estimator == "calibrate":
            state = {
                "q": q,
                "kinds": kinds,
                "noise": self.noise,
                "values": [m.values for m in self.measured],
                "starts": [fit.model for fit in self.fits],
                "parameters": self.parameters,
                "tcp_real": self.tcp_real,
            }
            self.executor = ProcessPoolExecutor(
                max_workers=c.workers, initializer=_worker_init, initargs=(state,)
            )

    def close(self) -> None:
        if self.executor is not None:
            self.executor.shutdown()

    def actual_rms(self, subsets: np.ndarray) -> np.ndarray:
        """(K, R) actual RMS per subset and campaign."""
        repeats, q = self.config.repeats, self.pool.q_deg
        out = np.empty((len(subsets), repeats))
        if self.executor is not None:
            tasks = [(r, s) for s in subsets for r in range(repeats)]
            per_batch = len(tasks) // (BATCHES_PER_WORKER * self.config.workers)
            chunk = max(1, min(MAX_TASKS_PER_BATCH, per_batch))
            batches = [tasks[i : i + chunk] for i in range(0, len(tasks), chunk)]
            flat: list[float] = []
            for res in self.executor.map(_calibrate_subsets, batches):
                flat.extend(res)
                self.bar.update(len(res))
            out[:] = np.array(flat).reshape(len(subsets), repeats)
        else:
            for r, lin in enumerate(self.lins):
                steps = calibrate_subsets(lin, subsets)
                for k in range(len(subsets)):
                    out[k, r] = tcp_rms_mm(steps.model(k), q, self.tcp_real)
                self.bar.update(len(subsets))
        return out

    def errors_of(self, subset: np.ndarray) -> np.ndarray:
        """Per pose and campaign |p_cal − p_real| (R·N,), mm."""
        from core.estimation import calibrate

        out = []
        q = self.pool.q_deg
        for r in range(self.config.repeats):
            if self.config.estimator == "calibrate":
                meas = self.measured[r].subset(subset)
                model = calibrate(
                    self.fits[r].model,
                    meas,
                    parameters=self.parameters,
                    noise=self.noise,
                    robust=LOSS,
                    assess=False,
                ).model
            else:
                model = calibrate_subsets(self.lins[r], [subset]).model(0)
            out.append(np.linalg.norm(tcp_positions(model, q) - self.tcp_real, axis=1))
        return np.concatenate(out)

    def metrics(self, subsets: np.ndarray) -> SubsetMetrics:
        """Every figure of ``subsets`` (K, M)."""
        figs = np.array(
            [subset_figures(self.E, self.E_w, self.row_pose, self.J_eval, s) for s in subsets]
        )
        rms = self.actual_rms(subsets)
        rms[~np.isfinite(figs[:, 1])] = np.nan  # rank-deficient subsets have no figure
        return SubsetMetrics(
            poses=subsets,
            o1=figs[:, 0],
            logdet=figs[:, 1],
            predicted_rms_mm=figs[:, 2],
            rms_mm=np.sqrt(np.mean(rms**2, axis=1)),
            rms_first_mm=rms[:, 0],
        )

    def size(self, nominal: RobotModel, size: int) -> SizeResult:
        """The random subsets of one size M, and the product's selection of M poses."""
        from core.selection import select_poses

        c = self.config
        rand = self.metrics(random_subsets(self.pool.n_poses, size, c.draws, self.rng))
        self.bar.set_postfix_str(f"selecting {size} poses")
        sel = select_poses(
            nominal,
            self.pool.q_deg,
            self.pool.kinds,
            size,
            criterion="D",
            method=c.selection_method,
            parameters=self.parameters,
            noise=self.noise,
            time_limit_s=c.selection_time_limit_s,
            seed=c.seed,
        )
        self.bar.set_postfix_str("")
        chosen = np.sort(np.asarray(sel.selected, dtype=int))[None, :]
        selected = self.metrics(chosen)
        selection = {
            "method": sel.method,
            "status": sel.status,
            "time_limited": bool(sel.time_limited),
            "elapsed_s": float(sel.elapsed_s),
            "logdet": float(sel.logdet),
            "bound": jsonable(sel.bound),
            "warnings": list(sel.warnings),
        }
        finite = np.isfinite(rand.o1) & (rand.o1 > 0)
        if not np.all(finite):
            self.warnings.append(
                f"M={size}: {int((~finite).sum())} random subsets cannot identify every "
                "parameter (O1 = 0); they are left out of the statistics"
            )
        order = np.flatnonzero(finite)[np.argsort(rand.o1[finite])]
        return SizeResult(
            size=size,
            random=rand,
            selected=selected,
            selection=selection,
            low_errors_mm=self.errors_of(rand.poses[order[0]]),
            high_errors_mm=self.errors_of(rand.poses[order[-1]]),
            selected_errors_mm=self.errors_of(chosen[0]),
        )


def run_study(
    nominal: RobotModel,
    real: RobotModel,
    config: StudyConfig | None = None,
    progress: bool = True,
    robot_name: str | None = None,
) -> StudyResult:
    """Run the seed's study (``app.study`` docstring) and return every figure.

    Parameters
    ----------
    nominal : the model the calibration starts from and the selection plans with.
    real : the robot that "is" (simulated measurements come from it), same structure.
    config : options (defaults: :class:`StudyConfig`).
    progress : show a tqdm bar on stderr.
    robot_name : the name the outputs show (default: the nominal model's).
    """
    from tqdm import tqdm

    t0 = time.perf_counter()
    config = config or StudyConfig()
    n_fits = len(config.sizes) * (config.draws + 1) * config.repeats
    bar = tqdm(total=n_fits, desc="study", unit="fit", disable=not progress, file=sys.stderr)
    exp: _Experiment | None = None
    try:
        exp = _Experiment(nominal, real, config, bar)
        results = [exp.size(nominal, size) for size in config.sizes]
    finally:
        bar.close()
        if exp is not None:
            exp.close()
    q = exp.pool.q_deg
    pool_rms = np.sqrt(np.mean([tcp_rms_mm(f.model, q, exp.tcp_real) ** 2 for f in exp.fits]))
    return StudyResult(
        robot=robot_name or nominal.name,
        config=config,
        pool=exp.pool,
        parameters=tuple(exp.parameters),
        unidentifiable=tuple(exp.ident.unidentifiable),
        pool_o1=float(observability_indices(exp.E, exp.pool.n_poses).O1),
        pool_predicted_rms_mm=float(predicted_rms_mm(exp.E_w, exp.J_eval)),
        pool_rms_mm=float(pool_rms),
        nominal_rms_mm=tcp_rms_mm(nominal, q, exp.tcp_real),
        sizes=tuple(results),
        elapsed_s=time.perf_counter() - t0,
        warnings=tuple(exp.warnings),
    )
