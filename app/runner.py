"""Engine calls off the event loop, timed into ``observa_engine_duration_seconds``.

By default the engine runs in a pool of worker *processes* (``OBSERVA_ENGINE_WORKERS``, spawn
start method), so CPU-bound selections never hold the event loop's GIL and ``/healthz`` answers
in milliseconds under load. With ``OBSERVA_ENGINE_PROCESSES=0`` it runs in worker threads of the
server process instead (at most ``OBSERVA_ENGINE_WORKERS`` at once), which starts faster (tests).
Functions handed to the runner must be importable module-level functions with picklable
arguments and results (core's frozen dataclasses and numpy arrays are).
"""

from __future__ import annotations

import asyncio
import functools
import multiprocessing
import pickle
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from typing import Any, TypeVar

import anyio.to_thread
from anyio import CapacityLimiter

from app.errors import EngineDefect, EngineUnavailableError
from app.metrics import Metrics
from core.errors import InputError

T = TypeVar("T")

__all__ = ["EngineDefect", "EngineRunner", "EngineUnavailableError", "guarded", "in_thread"]


def _picklable(exc: BaseException) -> bool:
    try:
        pickle.loads(pickle.dumps(exc))
    except Exception:  # noqa: BLE001 - any failure means it cannot cross a process boundary
        return False
    return True


def guarded(fn: Callable[..., T], *args: Any, **kwargs: Any) -> T:
    """``fn(*args, **kwargs)``. An :class:`core.errors.InputError` propagates as it is (→ 422;
    core/errors.py makes every subclass picklable); any other exception is a defect and
    becomes :class:`EngineDefect` (→ 500), which carries the original traceback as text out
    of a worker process whatever the original exception holds."""
    try:
        return fn(*args, **kwargs)
    except InputError as exc:
        if _picklable(exc):
            raise
        raise EngineDefect.of(exc) from exc
    except Exception as exc:
        raise EngineDefect.of(exc) from exc


def warm_up() -> bool:
    """Import the engine in a worker process (numpy, scipy, cvxpy) before the first request."""
    import core.estimation  # noqa: F401
    import core.relaxation  # noqa: F401
    import core.selection  # noqa: F401

    return True


class EngineRunner:
    """Runs CPU-bound engine work in worker processes (default) or threads."""

    def __init__(self, workers: int, metrics: Metrics, processes: bool = True) -> None:
        self.workers = workers
        self.metrics = metrics
        self.processes = processes
        self.limiter = CapacityLimiter(workers)
        self._pool: ProcessPoolExecutor | None = None

    def start(self) -> None:
        """Create the process pool and start importing the engine in every worker; in thread
        mode set the engine's BLAS policy for this process instead."""
        if not self.processes:
            from core.blas import ENGINE_BLAS_THREADS, limit_blas_threads

            limit_blas_threads(ENGINE_BLAS_THREADS)
        if self.processes and self._pool is None:
            self._pool = self._new_pool()
            for _ in range(self.workers):
                self._pool.submit(warm_up)

    def _new_pool(self) -> ProcessPoolExecutor:
        # Each worker process sets the engine's BLAS thread policy once, at start.
        from core.blas import ENGINE_BLAS_THREADS, limit_blas_threads

        return ProcessPoolExecutor(
            self.workers,
            mp_context=multiprocessing.get_context("spawn"),
            initializer=limit_blas_threads,
            initargs=(ENGINE_BLAS_THREADS,),
        )

    def close(self) -> None:
        """Stop the worker processes (queued work is cancelled, running work finishes)."""
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None

    async def run(self, operation: str, fn: Callable[..., T], *args: Any, **kwargs: Any) -> T:
        """``fn(*args, **kwargs)`` off the event loop; an ``InputError`` propagates (→ 422),
        any other exception as :class:`EngineDefect` (→ 500)."""
        call = functools.partial(guarded, fn, *args, **kwargs)
        start = time.perf_counter()
        try:
            if self._pool is not None:
                pool = self._pool
                try:
                    return await asyncio.get_running_loop().run_in_executor(pool, call)
                except BrokenProcessPool:
                    if self._pool is pool:
                        self._pool = self._new_pool()
                    raise EngineUnavailableError(
                        "an engine worker stopped unexpectedly; the workers were restarted,"
                        " please retry"
                    ) from None
            return await anyio.to_thread.run_sync(call, limiter=self.limiter)
        except InputError:
            self.metrics.engine_errors.labels(operation).inc()
            raise
        finally:
            self.metrics.engine.labels(operation).observe(time.perf_counter() - start)


async def in_thread(fn: Callable[..., T], *args: Any, **kwargs: Any) -> T:
    """``fn(*args, **kwargs)`` (blocking I/O such as the store) in anyio's default thread pool."""
    return await anyio.to_thread.run_sync(functools.partial(fn, *args, **kwargs))
