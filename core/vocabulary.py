"""The closed sets of words the engine and every interface share (one definition each).

``app/schemas`` imports these literals; nothing repeats them. The tuples are derived from the
literals so that a check and its type cannot drift apart.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal, get_args

#: How an engine computation ended (scipy's ``OptimizeResult.status`` in words).
#: ``converged``: met its tolerance / optimality test; ``time_limit``: stopped at ``time_limit_s``
#: with a valid best-so-far answer; ``iteration_limit``: stopped at its iteration cap with a valid
#: answer; ``partial``: done, but some items failed (e.g. unreachable compensation targets);
#: ``failed``: no usable answer.
Status = Literal["converged", "time_limit", "iteration_limit", "partial", "failed"]
STATUSES: tuple[str, ...] = get_args(Status)

#: Measurement kinds (CONVENTIONS.md): rows 6, 3, 1, 1, 1.
Measure = Literal["pose", "position", "x", "y", "z"]
MEASURES: tuple[str, ...] = get_args(Measure)

#: Selection criteria: D (ln det, the seed's O1), E (smallest eigenvalue), A (trace of inverse),
#: I (task space: the predicted TCP variance over the work poses, tr(W C); issue 13).
Criterion = Literal["D", "E", "A", "I"]
CRITERIA: tuple[str, ...] = get_args(Criterion)

#: Selection methods.
Method = Literal["auto", "greedy", "exchange", "relaxation"]
METHODS: tuple[str, ...] = get_args(Method)

#: Robust losses of the estimator.
RobustLoss = Literal["none", "huber", "cauchy"]
ROBUST_LOSSES: tuple[str, ...] = get_args(RobustLoss)

#: Link conventions (CONVENTIONS.md).
Convention = Literal["dh_hayati", "mdh", "dh", "urdf"]
CONVENTION_NAMES: tuple[str, ...] = get_args(Convention)


@dataclass(frozen=True, kw_only=True)
class Outcome:
    """How an engine computation ended, shared by every result dataclass (keyword-only fields,
    so a subclass's own fields come first and keep their order).

    status : one of :data:`STATUSES`.
    message : one sentence saying why it stopped.
    iterations : iterations (or swaps, solver iterations, …) of the main loop.
    elapsed_s : wall-clock seconds.
    warnings : sentences a person should read (inaccurate solves, flagged items, …).
    """

    status: Status
    message: str = ""
    iterations: int = 0
    elapsed_s: float = 0.0
    warnings: tuple[str, ...] = field(default_factory=tuple)
