"""Single-threaded BLAS for the small, skinny products of the hot kernels.

On a shared 2-core machine OpenBLAS's threads spin against other work: a (6 × 12) · (12 × 30,000)
product took 7 ms threaded under load against 0.2 ms on one thread. The kernels here are
memory-bound, so one thread is the faster choice; ``threadpoolctl`` sets it for the duration
(about 15 µs per use) and restores the caller's setting afterwards.
"""

from __future__ import annotations

import contextlib
import functools
from collections.abc import Iterator

from threadpoolctl import ThreadpoolController


@functools.cache
def _controller() -> ThreadpoolController:
    # Created on first use, not at import: it inspects the loaded libraries.
    return ThreadpoolController()


@contextlib.contextmanager
def single_threaded_blas() -> Iterator[None]:
    """Context in which BLAS calls of this process use one thread."""
    with _controller().limit(limits=1, user_api="blas"):
        yield
