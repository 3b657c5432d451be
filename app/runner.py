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

Progress of a job: while a heavy call runs, :class:`LiveProgress` reports to
:data:`JOB_PROGRESS` the call's ``operation``, the seconds computed and the share of the time
budget spent, merged with the engine's own reports when the function was given
``progress=app.workers.engine_progress`` (phase, fraction of the phase, swaps, best criterion so
far, certified bound; :class:`core.progress.Progress`), forwarded over the worker's pipe.
"""

from __future__ import annotations

import asyncio
import contextlib
import functools
import pickle
import time
import weakref
from collections import deque
from collections.abc import Callable
from contextvars import ContextVar
from typing import Any, TypeVar

import anyio.to_thread
from anyio import CapacityLimiter

from app.errors import EngineDefect, EngineTimeoutError, EngineUnavailableError
from app.metrics import Metrics
from app.workers import WorkerPool, engine_progress, with_progress_sink
from core.errors import InputError

T = TypeVar("T")

__all__ = [
    "EngineDefect",
    "EngineRunner",
    "EngineTimeoutError",
    "EngineUnavailableError",
    "engine_progress_callback",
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


def engine_progress_callback() -> Callable[[Any], None] | None:
    """The ``progress`` argument for an engine function run for a job
    (:func:`app.workers.engine_progress`), or None outside a job (nobody reads it)."""
    return engine_progress if JOB_PROGRESS.get() is not None else None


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
                live = ticker = None
                if report is not None:
                    live = LiveProgress(report, operation, budget)
                    ticker = asyncio.ensure_future(live.tick())
                try:
                    async with asyncio.timeout(limit_s):
                        return await self._heavy(call, None if live is None else live.engine)
                except TimeoutError:
                    raise EngineTimeoutError(operation, float(limit_s or 0.0)) from None
                finally:
                    if ticker is not None:
                        ticker.cancel()
                    if live is not None:
                        live.closed = True
            finally:
                self.lane.release()
        except InputError:
            self.metrics.engine_errors.labels(operation).inc()
            raise
        finally:
            self.metrics.engine.labels(operation).observe(time.perf_counter() - start)

    async def _heavy(
        self, call: Callable[[], T], on_progress: Callable[[dict[str, Any]], None] | None = None
    ) -> T:
        if self._pool is not None:
            return await self._pool.call(call, on_progress)
        sink = None
        if on_progress is not None:
            loop = asyncio.get_running_loop()
            forward = on_progress

            def sink(payload: dict[str, Any]) -> None:  # in the engine's thread
                with contextlib.suppress(RuntimeError):  # the loop closed: nobody listens
                    loop.call_soon_threadsafe(forward, payload)

        return await anyio.to_thread.run_sync(
            with_progress_sink(call, sink), limiter=self.limiter, abandon_on_cancel=True
        )


#: Engine report fields that stay on a job after the call that sent them (a selection's best
#: criterion and bound remain true while the route orders the poses).
CARRIED_FIELDS = ("best", "bound", "criterion")
#: Engine report fields copied into a job's progress when the engine sends them.
ENGINE_FIELDS = ("phase", "fraction", "iterations", "evaluations", *CARRIED_FIELDS)
_carried: weakref.WeakKeyDictionary[Callable[..., None], dict[str, Any]] = (
    weakref.WeakKeyDictionary()
)


class LiveProgress:
    """A running heavy call's progress for one job's ``report`` (:data:`JOB_PROGRESS`).

    Each report has ``operation``, ``elapsed_s`` (seconds computed) and ``budget_fraction``
    (share of the time budget spent, when there is one); ``phase`` and ``fraction`` are the
    engine's when it sent any (``fraction``: its share of the current phase when known),
    else the operation and the budget share; plus the engine's ``iterations``,
    ``evaluations``, ``best``, ``bound``, ``criterion`` when given (null: unknown).
    """

    def __init__(self, report: Callable[..., None], operation: str, budget: Any) -> None:
        self.report, self.operation = report, operation
        self.budget = float(budget) if isinstance(budget, int | float) and budget > 0 else None
        self.start = time.perf_counter()
        self.latest: dict[str, Any] = {}
        self.closed = False

    def fields(self) -> dict[str, Any]:
        elapsed = time.perf_counter() - self.start
        share = None if self.budget is None else min(elapsed / self.budget, 1.0)
        out: dict[str, Any] = {
            "phase": self.operation,
            "operation": self.operation,
            "fraction": share,
            "budget_fraction": share,
            "elapsed_s": round(elapsed, 3),
        }
        out.update(_carried.get(self.report, {}))
        for key in ENGINE_FIELDS:
            if self.latest.get(key) is not None:
                out[key] = self.latest[key]
        return out

    def engine(self, payload: dict[str, Any]) -> None:
        """An engine report (on the event loop): report it at once (the job throttles)."""
        if self.closed or not isinstance(payload, dict):
            return
        self.latest = payload
        kept = {k: payload[k] for k in CARRIED_FIELDS if payload.get(k) is not None}
        if kept:
            _carried.setdefault(self.report, {}).update(kept)
        self.report(**self.fields())

    async def tick(self) -> None:
        """Report every :data:`PROGRESS_PERIOD_S` (the time share grows between engine
        reports; the latest engine report is repeated, so a report the job dropped while it
        throttled is written later)."""
        while True:
            self.report(**self.fields())
            await asyncio.sleep(PROGRESS_PERIOD_S)


async def in_thread(fn: Callable[..., T], *args: Any, **kwargs: Any) -> T:
    """``fn(*args, **kwargs)`` (blocking I/O such as the store) in anyio's default thread pool."""
    return await anyio.to_thread.run_sync(functools.partial(fn, *args, **kwargs))
