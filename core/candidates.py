"""Candidate poses for selection: quasi-random joint readings within the joint limits.

Joint readings are drawn from a scrambled Sobol' sequence (``scipy.stats.qmc.Sobol``) over the
box of joint limits, so that a few thousand candidates cover joint space evenly (lower
discrepancy than uniform random draws). Optionally only poses whose TCP lies inside an
axis-aligned box of the base frame (the tracker's or the jig's measuring volume) are kept; draws
continue until ``count`` poses are found or ``max_draws`` joint readings were tried.

Measurement kinds: one kind for every candidate (``"position"``), a cycle pattern written as a
string of single coordinates (``"xyz"`` means x, y, z, x, y, z, …; ``"xz"`` alternates x and z),
or a sequence of kinds that is cycled over the candidates (``["pose", "position"]``).
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.stats import qmc

from core.errors import InputError
from core.feasibility import REASONS, Cell, check_poses
from core.instrument import Jig, check_kinds_measurable
from core.kinematics import tcp_positions
from core.measurements import KINDS, check_kinds
from core.robot import RobotModel
from core.vocabulary import Outcome

#: Default cap on joint readings tried per requested candidate when a TCP box is given.
DRAWS_PER_CANDIDATE = 200
#: log2 of the first batch of joint readings drawn while filling a box (then doubling).
_BATCH_LOG2 = 12


@dataclass(frozen=True)
class CandidateSet(Outcome):
    """Generated candidate poses.

    Attributes
    ----------
    q_deg : array, shape (N, n), joint readings in degrees, within the joint limits.
    kinds : array, shape (N,), the measurement kind of each candidate.
    tcp_mm : array, shape (N, 3), the nominal TCP positions (base frame, mm).
    requested : the ``count`` asked for.
    generated : N (less than ``requested`` only when the box rejected too many draws).
    draws : joint readings drawn in all.

    Outcome fields: ``status`` ``"converged"`` (``count`` generated) or ``"partial"`` (the box
    rejected too many draws); ``message``; ``iterations`` = ``draws``; ``elapsed_s``;
    ``warnings`` (e.g. fewer candidates than requested).
    """

    q_deg: np.ndarray
    kinds: np.ndarray
    tcp_mm: np.ndarray
    requested: int
    generated: int
    draws: int


def expand_kinds(kinds: str | Sequence[str], n_poses: int, where: str = "measure") -> np.ndarray:
    """Measurement kinds for ``n_poses`` poses, shape (n_poses,).

    ``kinds`` is one kind (broadcast), a string of single coordinates such as ``"xyz"`` (cycled:
    x, y, z, x, …), or a non-empty sequence of kinds (cycled over the poses).
    """
    if isinstance(kinds, str):
        if kinds in KINDS:
            return check_kinds(kinds, n_poses, where)
        if len(kinds) > 1 and set(kinds) <= {"x", "y", "z"}:
            return _cycle(list(kinds), n_poses)
        raise InputError(
            f"unknown measurement kind {kinds!r}; expected one of {list(KINDS)} or a "
            "cycle of single coordinates such as 'xyz'",
            field=where,
        )
    pattern = list(kinds)
    if not pattern:
        raise InputError("expected at least one measurement kind", field=where)
    check_kinds(pattern, len(pattern), where)
    return _cycle(pattern, n_poses)


def _cycle(pattern: list[str], n_poses: int) -> np.ndarray:
    reps = -(-n_poses // len(pattern))
    return np.array((pattern * reps)[:n_poses], dtype="<U8")


def _check_box(
    box_min_mm: Sequence[float] | None, box_max_mm: Sequence[float] | None
) -> tuple[np.ndarray, np.ndarray] | None:
    if box_min_mm is None and box_max_mm is None:
        return None
    if box_min_mm is None or box_max_mm is None:
        missing = "box.min" if box_min_mm is None else "box.max"
        raise InputError("a box needs both min and max (3 numbers each, mm)", field=missing)
    out = []
    for name, value in (("box.min", box_min_mm), ("box.max", box_max_mm)):
        try:
            arr = np.asarray(value, dtype=float)
        except (TypeError, ValueError):
            raise InputError("expected 3 numbers (x, y, z in mm)", field=name) from None
        if arr.shape != (3,) or not np.all(np.isfinite(arr)):
            raise InputError(
                f"expected 3 finite numbers (x, y, z in mm), got {value!r}", field=name
            )
        out.append(arr)
    lo, hi = out
    bad = np.flatnonzero(lo >= hi)
    if bad.size:
        axis = "xyz"[bad[0]]
        raise InputError(
            f"{axis} must be larger than box.min's ({hi[bad[0]]} <= {lo[bad[0]]} mm)",
            field="box.max",
        )
    return lo, hi


def generate_candidates(
    model: RobotModel,
    count: int,
    kinds: str | Sequence[str] = "position",
    seed: int | None = None,
    box_min_mm: Sequence[float] | None = None,
    box_max_mm: Sequence[float] | None = None,
    max_draws: int | None = None,
) -> CandidateSet:
    """Quasi-random candidate poses within the joint limits (and optionally a TCP box).

    Parameters
    ----------
    model : the robot; its joint limits (degrees, ±180 where unset) bound the draws.
    count : number of candidates wanted (≥ 1).
    kinds : measurement kind(s), see :func:`expand_kinds`; assigned in candidate order.
    seed : seed of the Sobol' scrambling; the same seed gives the same candidates.
    box_min_mm, box_max_mm : corners (x, y, z in mm, base frame) of the measuring volume; when
        given, only poses whose nominal TCP lies inside (bounds included) are kept.
    max_draws : joint readings tried at most when a box is given
        (default ``DRAWS_PER_CANDIDATE · count``, at least 10,000).

    Returns
    -------
    CandidateSet, with ``generated < requested`` and a warning when the box is too restrictive.
    """
    if isinstance(count, bool) or not isinstance(count, int | np.integer) or count < 1:
        raise InputError(f"expected a positive integer, got {count!r}", field="count")
    count = int(count)
    box = _check_box(box_min_mm, box_max_mm)
    if max_draws is None:
        max_draws = max(DRAWS_PER_CANDIDATE * count, 10_000)
    elif isinstance(max_draws, bool) or not isinstance(max_draws, int | np.integer):
        raise InputError(f"expected a positive integer, got {max_draws!r}", field="max_draws")
    if max_draws < count:
        raise InputError(f"expected at least count ({count}), got {max_draws}", field="max_draws")
    expand_kinds(kinds, 1)  # validate before drawing
    limits = model.joint_limits_deg()
    lo, hi = limits[:, 0], limits[:, 1]
    start = time.perf_counter()
    rng = np.random.default_rng(seed)
    sampler = qmc.Sobol(d=model.n_joints, scramble=True, seed=rng)
    warnings: list[str] = []

    if box is None:
        unit = sampler.random_base2(max(0, math.ceil(math.log2(count))))[:count]
        q = qmc.scale(unit, lo, hi)
        tcp = tcp_positions(model, q)
        draws = count
    else:
        kept_q: list[np.ndarray] = []
        kept_tcp: list[np.ndarray] = []
        found = draws = 0
        while found < count and draws < max_draws:
            # Doubling keeps the total drawn a power of 2 (Sobol' balance); truncate at the cap.
            log2 = max(_BATCH_LOG2, (draws.bit_length() - 1) if draws else 0)
            unit = sampler.random_base2(log2)[: max_draws - draws]
            batch = unit.shape[0]
            draws += batch
            q_b = qmc.scale(unit, lo, hi)
            tcp_b = tcp_positions(model, q_b)
            inside = np.all((tcp_b >= box[0]) & (tcp_b <= box[1]), axis=1)
            kept_q.append(q_b[inside])
            kept_tcp.append(tcp_b[inside])
            found += int(inside.sum())
        q = np.concatenate(kept_q)[:count]
        tcp = np.concatenate(kept_tcp)[:count]
        if q.shape[0] < count:
            warnings.append(
                f"box: only {q.shape[0]} of {count} candidates have their TCP inside the box "
                f"after {draws} draws; enlarge the box or raise max_draws"
            )
    n = q.shape[0]
    kinds_arr = expand_kinds(kinds, n) if n else np.empty(0, dtype="<U8")
    return CandidateSet(
        q_deg=q,
        kinds=kinds_arr,
        tcp_mm=tcp,
        requested=count,
        generated=n,
        draws=draws,
        status="converged" if n == count else "partial",
        message=f"{n} of {count} candidates generated from {draws} draws",
        iterations=draws,
        elapsed_s=time.perf_counter() - start,
        warnings=tuple(warnings),
    )


class InfeasibleCellError(InputError):
    """Too few measurable poses exist within the draw budget (the cell is too restrictive)."""


@dataclass(frozen=True, kw_only=True)
class FeasibleCandidates(Outcome):
    """Candidate poses the cell can measure (:func:`core.feasibility.check_poses` passed).

    q_deg : array (N, n), degrees; kinds : array (N,); tcp_mm : array (N, 3), base frame, mm.
    requested : the ``count`` asked for; draws : joint readings drawn in all.
    rejected : {reason: draws rejected for it (first failing reason)}, every reason present.
    """

    q_deg: np.ndarray
    kinds: np.ndarray
    tcp_mm: np.ndarray
    requested: int
    draws: int
    rejected: dict[str, int]


def generate_feasible_candidates(
    model: RobotModel,
    count: int,
    cell: Cell,
    kinds: str | Sequence[str] | None = None,
    seed: int | None = None,
    box_min_mm: Sequence[float] | None = None,
    box_max_mm: Sequence[float] | None = None,
    max_draws: int | None = None,
) -> FeasibleCandidates:
    """``count`` quasi-random poses that pass every check of ``cell`` (and the TCP box).

    Joint readings come from one scrambled Sobol' sequence over the joint limits, in batches
    that double (the total stays a power of 2, keeping Sobol' balance); every batch is checked
    at once with :func:`core.feasibility.check_poses` and the measurable poses kept, in draw
    order, until ``count`` are found.

    Parameters
    ----------
    model : the robot.
    count : measurable candidates wanted (≥ 1).
    cell : link radii, obstacles, clearance and instrument.
    kinds : measurement kind(s) (:func:`expand_kinds`); default ``"position"``, or the jig's
        measured coordinates cycled when the instrument is a :class:`core.instrument.Jig`.
    seed : Sobol' scrambling seed (same seed, same candidates).
    box_min_mm, box_max_mm : optional TCP box (mm, base frame); outside counts as ``range``.
    max_draws : readings drawn at most (default ``DRAWS_PER_CANDIDATE · count``, ≥ 10,000).

    Raises
    ------
    InfeasibleCellError (field ``count``) when fewer than ``count`` measurable poses were found
    within ``max_draws``, with the rejected counts by reason in the message.
    """
    start = time.perf_counter()
    if isinstance(count, bool) or not isinstance(count, int | np.integer) or count < 1:
        raise InfeasibleCellError(f"expected a positive integer, got {count!r}", "count")
    count = int(count)
    box = _check_box(box_min_mm, box_max_mm)
    if max_draws is None:
        max_draws = max(DRAWS_PER_CANDIDATE * count, 10_000)
    if isinstance(max_draws, bool) or not isinstance(max_draws, int | np.integer):
        raise InfeasibleCellError(f"expected a positive integer, got {max_draws!r}", "max_draws")
    if max_draws < count:
        raise InfeasibleCellError(
            f"expected at least count ({count}), got {max_draws}", "max_draws"
        )
    if kinds is None:
        kinds = list(cell.instrument.measures) if isinstance(cell.instrument, Jig) else "position"
    kinds_arr = expand_kinds(kinds, count)
    check_kinds_measurable(kinds_arr, cell.instrument)
    limits = model.joint_limits_deg()
    sampler = qmc.Sobol(d=model.n_joints, scramble=True, seed=np.random.default_rng(seed))
    rejected = dict.fromkeys(REASONS, 0)
    kept_q: list[np.ndarray] = []
    found = draws = 0
    while found < count and draws < max_draws:
        log2 = max(_BATCH_LOG2, (draws.bit_length() - 1) if draws else 0)
        unit = sampler.random_base2(log2)[: max_draws - draws]
        draws += unit.shape[0]
        q_b = qmc.scale(unit, limits[:, 0], limits[:, 1])
        check = check_poses(model, q_b, cell)
        ok = check.feasible
        if box is not None:
            tcp_b = tcp_positions(model, q_b)
            outside = ok & ~np.all((tcp_b >= box[0]) & (tcp_b <= box[1]), axis=1)
            ok = ok & ~outside
            rejected["range"] += int(outside.sum())
        for reason, n in check.counts.items():
            rejected[reason] += n
        kept_q.append(q_b[ok])
        found += int(ok.sum())
    q = np.concatenate(kept_q)[:count]
    if q.shape[0] < count:
        why = ", ".join(f"{r} {n}" for r, n in rejected.items() if n)
        raise InfeasibleCellError(
            f"only {q.shape[0]} of {count} poses are measurable after {draws} draws "
            f"(rejected: {why}); move the instrument or obstacles, reduce link radii or "
            "clearance, or ask for fewer",
            "count",
        )
    # Rejections beyond the last kept pose are counted too: they were drawn and checked.
    return FeasibleCandidates(
        q_deg=q,
        kinds=kinds_arr,
        tcp_mm=tcp_positions(model, q),
        requested=count,
        draws=draws,
        rejected=rejected,
        status="converged",
        message=f"{count} measurable poses from {draws} draws",
        elapsed_s=time.perf_counter() - start,
        warnings=check.warnings,
    )
