"""Engine calls off the event loop, timed into ``observa_engine_duration_seconds``.

Two lanes: cheap operations (:data:`CHEAP_OPERATIONS`: fk, observability, candidates,
compensation) run in threads of the server process and never wait behind heavy ones; heavy
operations (selections, calibrations, ...) run in killable worker *processes*
(:mod:`app.workers`; ``OBSERVA_ENGINE_WORKERS``, spawn start method), at most one per worker, the
others queued in FIFO order, so CPU-bound selections never hold the event loop's GIL and
``/healthz`` answers in milliseconds under load. With ``OBSERVA_ENGINE_PROCESSES=0`` heavy calls
run in worker threads of the server process instead (at most ``OBSERVA_ENGINE_WORKERS`` at
once), which starts faster (tests).
Functions handed to the runner must be importable module-level functions with picklable
arguments and results (core's frozen dataclasses and numpy arrays are).
"""

from __future__ import annotations

import asyncio
import contextlib
import functools
import pickle
import time
from collections import deque
from collections.abc import Callable
from contextvars import ContextVar
from typing import Any, TypeVar

import anyio.to_thread
from anyio import CapacityLimiter

from app.errors import EngineDefect, EngineTimeoutError, EngineUnavailableError
from app.metrics import Metrics
from app.workers import WorkerPool
from core.errors import InputError

T = TypeVar("T")

__all__ = [
    "EngineDefect",
    "EngineRunner",
    "EngineTimeoutError",
    "EngineUnavailableError",
    "guarded",
    "in_thread",
]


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


#: Operations that never wait behind heavy ones: they run in threads of the server process
#: (milliseconds of numpy each), in a lane of their own. Any other operation is heavy: it runs
#: in the killable engine workers, at most ``engine_workers`` at once, the rest queued.
CHEAP_OPERATIONS = frozenset({"fk", "observability", "candidates", "compensation"})
#: Threads of the cheap lane.
CHEAP_THREADS = 4
#: Seconds between progress updates of a running job's engine call.
PROGRESS_PERIOD_S = 0.5

#: Where a job's engine calls report progress (set by :mod:`app.jobs` around a job's request;
#: None for a synchronous request). Called with ``phase`` and keyword fields.
JOB_PROGRESS: ContextVar[Callable[..., None] | None] = ContextVar(
    "observa_job_progress", default=None
)


class HeavyLane:
    """At most ``size`` heavy calls at once, the others waiting in FIFO order; counts both.

    :meth:`drain` refuses every waiting and every later call (the server is stopping)."""

    def __init__(self, size: int) -> None:
        self.size = size
        self.running = 0
        self._waiters: deque[asyncio.Future[None]] = deque()
        self.draining = False

    @property
    def waiting(self) -> int:
        return sum(1 for w in self._waiters if not w.done())

    def _refused(self) -> EngineUnavailableError:
        return EngineUnavailableError("the service is stopping; please retry on another replica")

    async def acquire(self) -> None:
        if self.draining:
            raise self._refused()
        if self.running < self.size and not self.waiting:
            self.running += 1
            return
        waiter: asyncio.Future[None] = asyncio.get_running_loop().create_future()
        self._waiters.append(waiter)
        try:
            await waiter
        except asyncio.CancelledError:
            if waiter.done() and not waiter.cancelled() and waiter.exception() is None:
                self.release()  # the slot was handed over just as the caller went away
            raise
        finally:
            with contextlib.suppress(ValueError):
                self._waiters.remove(waiter)

    def release(self) -> None:
        while self._waiters:
            waiter = self._waiters.popleft()
            if not waiter.done():
                waiter.set_result(None)  # the slot passes to the next in line
                return
        self.running -= 1

    def drain(self) -> None:
        self.draining = True
        for waiter in self._waiters:
            if not waiter.done():
                waiter.set_exception(self._refused())


class EngineRunner:
    """Runs engine work off the event loop in two lanes (see :data:`CHEAP_OPERATIONS`): cheap
    calls in threads; heavy calls in killable worker processes (default) or threads."""

    def __init__(
        self,
        workers: int,
        metrics: Metrics,
        processes: bool = True,
        initializer: Callable[..., Any] | None = None,
        initargs: tuple[Any, ...] = (),
    ) -> None:
        self.workers = workers
        self.metrics = metrics
        self.processes = processes
        self.limiter = CapacityLimiter(workers)
        self.cheap_limiter = CapacityLimiter(CHEAP_THREADS)
        self.lane = HeavyLane(workers)
        self._initializer = initializer
        self._initargs = initargs
        self._pool: WorkerPool | None = None

    def start(self) -> None:
        """Start the worker processes (each sets the engine's BLAS thread policy, then imports
        the engine while the server starts); in thread mode set the BLAS policy for this
        process instead."""
        if not self.processes:
            from core.blas import ENGINE_BLAS_THREADS, limit_blas_threads

            limit_blas_threads(ENGINE_BLAS_THREADS)
        if self.processes and self._pool is None:
            initializer, initargs = self._initializer, self._initargs
            if initializer is None:
                from core.blas import ENGINE_BLAS_THREADS, limit_blas_threads

                initializer, initargs = limit_blas_threads, (ENGINE_BLAS_THREADS,)
            self._pool = WorkerPool(self.workers, initializer, initargs, warm_up=warm_up)
            self._pool.start()

    def worker_pids(self) -> list[int]:
        """Process ids of the engine workers (empty in threads mode)."""
        return [] if self._pool is None else self._pool.pids()

    def drain(self) -> None:
        """The server is stopping: refuse queued and new heavy calls (503); running ones go on."""
        self.lane.drain()

    def kill_running(self) -> int:
        """Stop every running heavy call now (end of the shutdown grace period)."""
        return 0 if self._pool is None else self._pool.kill_running()

    def close(self) -> None:
        """Kill the worker processes (idempotent)."""
        self.lane.drain()
        if self._pool is not None:
            self._pool.close()
            self._pool = None

    async def run(self, operation: str, fn: Callable[..., T], *args: Any, **kwargs: Any) -> T:
        """``fn(*args, **kwargs)`` off the event loop; an ``InputError`` propagates (→ 422),
        any other exception as :class:`EngineDefect` (→ 500). Cancelling the awaiting task
        (client gone, job cancelled) stops a heavy call's worker process at once."""
        return await self.run_limited(operation, None, fn, *args, **kwargs)

    async def run_limited(
        self,
        operation: str,
        limit_s: float | None,
        fn: Callable[..., T],
        *args: Any,
        **kwargs: Any,
    ) -> T:
        """:meth:`run`, stopped after ``limit_s`` seconds of computing (not counting the wait
        for a worker) with :class:`EngineTimeoutError`."""
        call = functools.partial(guarded, fn, *args, **kwargs)
        start = time.perf_counter()
        try:
            if operation in CHEAP_OPERATIONS:
                return await anyio.to_thread.run_sync(call, limiter=self.cheap_limiter)
            await self.lane.acquire()
            try:
                budget = limit_s if limit_s is not None else kwargs.get("time_limit_s")
                report = JOB_PROGRESS.get()
                ticker = None
                if report is not None:
                    ticker = asyncio.ensure_future(_tick(report, operation, budget))
                try:
                    async with asyncio.timeout(limit_s):
                        return await self._heavy(call)
                except TimeoutError:
                    raise EngineTimeoutError(operation, float(limit_s or 0.0)) from None
                finally:
                    if ticker is not None:
                        ticker.cancel()
            finally:
                self.lane.release()
        except InputError:
            self.metrics.engine_errors.labels(operation).inc()
            raise
        finally:
            self.metrics.engine.labels(operation).observe(time.perf_counter() - start)

    async def _heavy(self, call: Callable[[], T]) -> T:
        if self._pool is not None:
            return await self._pool.call(call)
        return await anyio.to_thread.run_sync(call, limiter=self.limiter, abandon_on_cancel=True)


async def _tick(report: Callable[..., None], operation: str, budget: Any) -> None:
    """Report a running engine call's phase and, when it has a time budget, the fraction of
    it spent (an upper bound on the fraction of the work left undone is not known)."""
    start = time.perf_counter()
    while True:
        elapsed = time.perf_counter() - start
        fraction = None
        if isinstance(budget, int | float) and budget > 0:
            fraction = min(elapsed / float(budget), 1.0)
        report(phase=operation, fraction=fraction, elapsed_s=round(elapsed, 3))
        await asyncio.sleep(PROGRESS_PERIOD_S)


async def in_thread(fn: Callable[..., T], *args: Any, **kwargs: Any) -> T:
    """``fn(*args, **kwargs)`` (blocking I/O such as the store) in anyio's default thread pool."""
    return await anyio.to_thread.run_sync(functools.partial(fn, *args, **kwargs))
