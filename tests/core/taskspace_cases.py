"""Tiny task-space selection cases shared by the I-criterion tests (exhaustive search is cheap)."""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

from core.candidates import generate_candidates
from core.measurements import Noise
from core.robot import load_example
from core.task_space import information_blocks, predicted_variance, prior_information, work_region

MODEL = load_example("seed")
NOISE = Noise(position_mm=0.02, orientation_deg=0.01)
#: Nine parameters that 3 position poses identify (so M = 3…5 of 12 is a real choice).
P9 = ["j1.theta", "j2.theta", "j2.a", "j3.theta", "j3.d", "j4.d", "j5.theta", "tool.x", "tool.z"]


@dataclass(frozen=True)
class Case:
    U: np.ndarray  # (N, r, L)
    W: np.ndarray
    X0: np.ndarray | None
    parameters: tuple[str, ...]


def tiny_case(seed: int = 3, n: int = 12, prior: bool = False, kinds: str = "position") -> Case:
    cand = generate_candidates(MODEL, n, kinds, seed=seed)
    blk = information_blocks(MODEL, cand.q_deg, cand.kinds, P9, NOISE)
    work = work_region(MODEL, generate_candidates(MODEL, 40, seed=seed + 100).q_deg, P9)
    X0 = None
    if prior:
        measured = generate_candidates(MODEL, 2, "x", seed=seed + 200).q_deg
        X0 = prior_information(MODEL, measured, "x", blk.parameters, NOISE)
    return Case(blk.U, work.W, X0, blk.parameters)


def value(case: Case, subset) -> float:
    """tr(W X_S⁻¹) computed directly (inverse of the summed information)."""
    U = case.U[list(subset)]
    X = np.einsum("nri,nrj->ij", U, U)
    if case.X0 is not None:
        X = X + case.X0
    return predicted_variance(case.W, X)


def exhaustive(case: Case, count: int, required=()) -> tuple[float, tuple[int, ...]]:
    """(min value, argmin subset) over every subset of ``count`` candidates with ``required``."""
    n = case.U.shape[0]
    free = [i for i in range(n) if i not in set(required)]
    best, arg = math.inf, ()
    for rest in itertools.combinations(free, count - len(required)):
        subset = tuple(sorted(tuple(required) + rest))
        v = value(case, subset)
        if v < best:
            best, arg = v, subset
    return best, arg


def exhaustive_logdet(case: Case, count: int) -> float:
    n = case.U.shape[0]
    best = -math.inf
    for subset in itertools.combinations(range(n), count):
        U = case.U[list(subset)]
        X = np.einsum("nri,nrj->ij", U, U) + (0 if case.X0 is None else case.X0)
        sign, ld = np.linalg.slogdet(X)
        if sign > 0:
            best = max(best, ld)
    return best


def medium_case(kinds="position", n=300) -> tuple[np.ndarray, np.ndarray]:
    """(U, W) of n candidates on every identifiable parameter (L = 27 for position)."""
    cand = generate_candidates(MODEL, n, kinds, seed=5)
    blk = information_blocks(MODEL, cand.q_deg, cand.kinds, None, NOISE)
    work = work_region(MODEL, generate_candidates(MODEL, 50, seed=6).q_deg, blk.parameters)
    return blk.U, work.W
