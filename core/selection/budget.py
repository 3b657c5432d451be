"""The time limit of one selection, and what an exchange run returns.

The amount of search is fixed by counts (restarts, swaps, relaxation iterations); the clock
only stops work when the caller's ``time_limit_s`` is reached, and then the result says so
(``status="time_limit"``). Without a time limit the deadline is infinite: same input, same
answer.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from core.progress import Reporter
from core.vocabulary import Status

#: Cap on exchange iterations (accepted swaps) per exchange run.
MAX_SWAPS = 10_000


class Clock:
    """Wall clock of one selection against its optional deadline (``hit`` once passed), and
    where its phases report progress (:class:`core.progress.Reporter`; silent by default)."""

    def __init__(self, time_limit_s: float | None, progress: Reporter | None = None) -> None:
        self.progress = Reporter(None) if progress is None else progress
        self.start = time.perf_counter()
        self.deadline = math.inf if time_limit_s is None else self.start + time_limit_s
        self.hit = False

    def over(self) -> bool:
        """True (and ``hit`` set) once the deadline has passed."""
        if time.perf_counter() >= self.deadline:
            self.hit = True
        return self.hit

    def remaining(self) -> float:
        """Seconds to the deadline (inf without a time limit)."""
        return self.deadline - time.perf_counter()

    def elapsed(self) -> float:
        return time.perf_counter() - self.start


@dataclass
class ExchangeOutcome:
    """One exchange run: the selection, its (work-coordinate) criterion value, swaps, status."""

    selected: np.ndarray
    value: float
    swaps: int
    status: Status
