"""The BLAS thread policy of engine processes: one thread for the small, skinny products.

On a shared 2-core machine OpenBLAS's threads spin against other work: a (6 × 12) · (12 × 30,000)
product took 7 ms threaded under load against 0.2 ms on one thread, and the first-order
relaxation at N = 1,000 converged in 1 s single-threaded but hit its time cap threaded. The
kernels are memory-bound, so one thread is the faster choice.

The policy belongs to the process set-up, not to each engine call: :func:`limit_blas_threads`
is called once by the service's worker initializer (``app/runner.py``), at the start of the
thread-mode server, and by ``bench/`` scripts. :func:`single_threaded_blas` remains for callers
that need a temporary limit inside a process whose policy is not set (about 15 µs per use).
"""

from __future__ import annotations

import contextlib
import functools
import os
from collections.abc import Callable, Iterator
from typing import ParamSpec, TypeVar

from threadpoolctl import ThreadpoolController

P = ParamSpec("P")
R = TypeVar("R")

#: BLAS threads of engine processes (see the module docstring).
ENGINE_BLAS_THREADS = 1
#: Environment variables read by OpenBLAS, OpenMP and MKL when they are loaded.
_THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
#: The active process-wide limit (kept referenced so that it stays in force).
_process_limit: object | None = None


@functools.cache
def _controller() -> ThreadpoolController:
    # Created on first use, not at import: it inspects the loaded libraries.
    return ThreadpoolController()


def limit_blas_threads(threads: int = ENGINE_BLAS_THREADS) -> None:
    """Limit every BLAS of this process to ``threads`` threads, for the rest of its life.

    Sets the libraries' environment variables (for BLAS loaded later), loads numpy's and
    scipy's BLAS, and limits them now (threadpoolctl). Meant for process set-up: a
    ``ProcessPoolExecutor`` initializer, the start of a server or a benchmark.
    """
    global _process_limit
    if isinstance(threads, bool) or not isinstance(threads, int) or threads < 1:
        raise ValueError(f"threads: expected a positive integer, got {threads!r}")
    for var in _THREAD_VARIABLES:
        os.environ[var] = str(threads)
    import numpy  # noqa: F401  (loads numpy's BLAS so that the limit reaches it)
    import scipy.linalg  # noqa: F401  (scipy ships its own BLAS)

    _controller.cache_clear()  # the libraries loaded since the last inspection
    _process_limit = _controller().limit(limits=threads, user_api="blas")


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
