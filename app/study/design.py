"""The study's design: its options, the jig's pose pool and the random subsets drawn from it."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from core.errors import InputError
from core.robot import RobotModel

#: How a subset is calibrated (``app.study`` docstring).
ESTIMATORS = ("gauss-newton", "calibrate")
#: The jig's measured coordinate cycles over the pool (docs/conventions.md, measurement kinds).
JIG_KINDS = ("x", "y", "z")


@dataclass(frozen=True)
class StudyConfig:
    """Options of one study run (defaults: the seed's design on a 6 × 30 jig pool).

    Attributes
    ----------
    sizes : subset sizes M.
    draws : random subsets per M.
    clusters, cluster_size, spread_deg : the pool (``app.study`` docstring); degrees.
    noise_mm : σ of each jig reading, mm.
    repeats : independent measurement campaigns of the pool.
    seed : everything random derives from it.
    estimator : ``"gauss-newton"`` or ``"calibrate"`` (``app.study`` docstring).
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
            raise InputError(f"expected subset sizes in 1..{n_pool}, got {list(sizes)}", "sizes")
        for name in ("draws", "clusters", "cluster_size", "repeats", "workers"):
            if int(getattr(self, name)) < 1:
                raise InputError(f"expected a positive integer, got {getattr(self, name)}", name)
        if not (math.isfinite(self.spread_deg) and self.spread_deg > 0):
            raise InputError(f"expected a positive angle, got {self.spread_deg}", "spread_deg")
        if not (math.isfinite(self.noise_mm) and self.noise_mm > 0):
            raise InputError(f"expected a positive length, got {self.noise_mm}", "noise_mm")
        if self.estimator not in ESTIMATORS:
            raise InputError(
                f"expected one of {list(ESTIMATORS)}, got {self.estimator!r}", "estimator"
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


def random_subsets(n_pool: int, size: int, draws: int, rng: np.random.Generator) -> np.ndarray:
    """(draws, size) sorted subsets of 0 … n_pool − 1 without replacement, each uniform."""
    keys = rng.random((draws, n_pool))
    return np.sort(np.argpartition(keys, size - 1, axis=1)[:, :size], axis=1)
