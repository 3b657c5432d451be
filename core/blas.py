"""Single-threaded BLAS for the small, skinny products of the hot kernels.

On a shared 2-core machine OpenBLAS's threads spin against other work: a (6 × 12) · (12 × 30,000)
product took 7 ms threaded under load against 0.2 ms on one thread. The kernels here are
memory-bound, so one thread is the faster choice; ``threadpoolctl`` sets it for the duration
(about 15 µs per use) and restores the caller's setting afterwards.
"""

from __future__ import annotations

import contextlib
import functools
from collections.abc import Callable, Iterator
from typing import ParamSpec, TypeVar

from threadpoolctl import ThreadpoolController

P = ParamSpec("P")
R = TypeVar("R")


@functools.cache
def _controller() -> ThreadpoolController:
    # Created on first use, not at import: it inspects the loaded libraries.
    return ThreadpoolController()


@contextlib.contextmanager
def single_threaded_blas() -> Iterator[None]:
    """Context in which BLAS calls of this process use one thread."""
    with _controller().limit(limits=1, user_api="blas"):
        yield


def blas_single_threaded(fn: Callable[P, R]) -> Callable[P, R]:
    """Decorator: run ``fn`` inside :func:`single_threaded_blas`."""

    @functools.wraps(fn)
    def wrapper(*args: P.args, **kwargs: P.kwargs) -> R:
        with single_threaded_blas():
            return fn(*args, **kwargs)

    return wrapper
