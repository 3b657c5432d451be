"""Engine worker processes that can be stopped in the middle of a call.

``concurrent.futures.ProcessPoolExecutor`` cannot stop one running call: a cancelled future whose
call has started runs on, and its CPU time is spent for nobody. :class:`WorkerPool` keeps
``size`` warm worker processes (spawn start method; the engine imported once), gives each call
to one idle worker over a pipe, and when the awaiting task is cancelled (the client went away,
the job was cancelled, the time limit passed, the server is stopping) it kills that worker with
SIGKILL and starts a replacement: the engine stops at once, with no flag checked inside core.

A call may report progress before its reply: the engine function is given the module-level
:func:`engine_progress` as its ``progress`` callback (picklable by reference); in a worker it
sends ``("progress", payload)`` over the pipe, and :meth:`WorkerPool.call` passes each payload to
its ``on_progress`` callback before the ``("ok", value)`` or ``("err", exception)`` reply. In
thread mode :func:`with_progress_sink` routes it the same way.

Workers never outlive the server: each sets the Linux parent-death signal
(``prctl(PR_SET_PDEATHSIG, SIGKILL)`` through ctypes) and also runs a watchdog thread that exits
when its parent process is gone (other platforms, and the case where the thread that started the
worker ended). Workers ignore SIGINT and SIGTERM: the server decides when they stop, so a
signal sent to the whole process group does not cut the shutdown grace period short.
"""

from __future__ import annotations

import asyncio
import contextlib
import ctypes
import dataclasses
import multiprocessing
import os
import signal
import sys
import threading
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from contextvars import ContextVar
from multiprocessing.connection import Connection
from multiprocessing.process import BaseProcess
from typing import Any

# Nothing heavy at import: a new worker imports this module first, and until it has run
# _die_with_parent it would outlive a server killed meanwhile.

#: ``PR_SET_PDEATHSIG`` of <linux/prctl.h>: the signal the kernel sends when the parent dies.
PR_SET_PDEATHSIG = 1
#: Seconds between the watchdog's checks that the parent process is alive.
WATCHDOG_PERIOD_S = 0.5


def _die_with_parent(parent_pid: int) -> None:
    """Arrange for this process to end when ``parent_pid`` ends (see module doc)."""
    if sys.platform.startswith("linux"):
        with contextlib.suppress(OSError, AttributeError):
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    if os.getppid() != parent_pid:  # the parent died before prctl took effect
        os._exit(0)

    def watch() -> None:
        while True:
            time.sleep(WATCHDOG_PERIOD_S)
            if os.getppid() != parent_pid:
                os._exit(0)

    threading.Thread(target=watch, name="observa-parent-watchdog", daemon=True).start()


#: Where :func:`engine_progress` sends the running call's progress (None: nobody listens). Set
#: per call: by the worker process around each call, or by :func:`with_progress_sink`.
_PROGRESS_SINK: ContextVar[Callable[[dict[str, Any]], None] | None] = ContextVar(
    "observa_progress_sink", default=None
)


def progress_payload(progress: Any) -> dict[str, Any]:
    """A progress report as a plain dict (a :class:`core.progress.Progress` or a mapping)."""
    if dataclasses.is_dataclass(progress) and not isinstance(progress, type):
        return dataclasses.asdict(progress)
    return dict(progress)


def engine_progress(progress: Any) -> None:
    """The ``progress`` callback handed to engine functions (module-level, so it pickles by
    reference into a worker process): forwards the report to the running call's sink, if any.
    A failing sink never fails the engine call."""
    sink = _PROGRESS_SINK.get()
    if sink is not None:
        with contextlib.suppress(Exception):
            sink(progress_payload(progress))


def with_progress_sink(
    fn: Callable[[], Any], sink: Callable[[dict[str, Any]], None] | None
) -> Callable[[], Any]:
    """``fn`` with :func:`engine_progress` reporting to ``sink`` while it runs (thread mode)."""

    def run() -> Any:
        token = _PROGRESS_SINK.set(sink)
        try:
            return fn()
        finally:
            _PROGRESS_SINK.reset(token)

    return run


def _pipe_sink(conn: Connection) -> Callable[[dict[str, Any]], None]:
    def send(payload: dict[str, Any]) -> None:
        conn.send(("progress", payload))

    return send


def worker_main(
    conn: Connection,
    parent_pid: int,
    initializer: Callable[..., Any] | None,
    initargs: tuple[Any, ...],
    warm_up: Callable[[], Any] | None,
) -> None:
    """A worker's life: set up, then answer ``("ok", value)`` or ``("err", exception)`` to each
    ``(callable, wants_progress)`` received (a zero-argument callable; with ``wants_progress``,
    ``("progress", payload)`` messages may come first), until the pipe closes."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    _die_with_parent(parent_pid)
    if initializer is not None:
        initializer(*initargs)
    if warm_up is not None:
        warm_up()
    while True:
        try:
            call = conn.recv()
        except (EOFError, OSError):
            return
        fn, wants_progress = call if isinstance(call, tuple) else (call, False)
        try:
            run = with_progress_sink(fn, _pipe_sink(conn) if wants_progress else None)
            reply: tuple[str, Any] = ("ok", run())
        except BaseException as exc:  # noqa: BLE001 - every failure goes back to the caller
            reply = ("err", exc)
        try:
            conn.send(reply)
        except Exception as exc:  # noqa: BLE001 - an unpicklable value or exception
            from app.errors import EngineDefect

            conn.send(("err", EngineDefect.of(exc)))


class _Worker:
    """One worker process and the parent's end of its pipe."""

    def __init__(self, process: BaseProcess, conn: Connection) -> None:
        self.process = process
        self.conn = conn

    @property
    def pid(self) -> int | None:
        return self.process.pid

    def kill(self) -> None:
        """SIGKILL the process (the engine stops at once) and release the pipe."""
        with contextlib.suppress(Exception):
            self.process.kill()
        with contextlib.suppress(Exception):
            self.conn.close()

    def reap(self, timeout: float = 0.0) -> None:
        """Collect the exit status (no zombie left behind)."""
        with contextlib.suppress(Exception):
            self.process.join(timeout)


class WorkerPool:
    """``size`` killable engine worker processes; :meth:`call` runs one callable in one of them
    (the caller keeps at most ``size`` calls running at once: :class:`app.runner.EngineRunner`).

    Start workers and call :meth:`call` from the event loop's thread (the thread that starts a
    worker is, for the kernel, the parent whose death kills it).
    """

    def __init__(
        self,
        size: int,
        initializer: Callable[..., Any] | None = None,
        initargs: tuple[Any, ...] = (),
        warm_up: Callable[[], Any] | None = None,
    ) -> None:
        self.size = size
        self._context = multiprocessing.get_context("spawn")
        self._initializer = initializer
        self._initargs = initargs
        self._warm_up = warm_up
        self._idle: list[_Worker] = []
        self._busy: set[_Worker] = set()
        self._dead: list[_Worker] = []
        # Pipe reads and writes block; they run in these threads, never on the event loop.
        self._io = ThreadPoolExecutor(max_workers=2 * size + 2, thread_name_prefix="observa-pipe")
        self.closed = False

    def _spawn(self) -> _Worker:
        parent, child = self._context.Pipe(duplex=True)
        process = self._context.Process(
            target=worker_main,
            args=(child, os.getpid(), self._initializer, self._initargs, self._warm_up),
            name="observa-engine",
            daemon=True,
        )
        process.start()
        child.close()
        return _Worker(process, parent)

    def start(self) -> None:
        """Start the worker processes (they import the engine while the server starts)."""
        while len(self._idle) + len(self._busy) < self.size:
            self._idle.append(self._spawn())

    def pids(self) -> list[int]:
        """Process ids of the live workers (tests, diagnostics)."""
        return [w.pid for w in [*self._idle, *self._busy] if w.pid is not None]

    @property
    def running(self) -> int:
        """Calls being computed now."""
        return len(self._busy)

    def _retire(self, worker: _Worker) -> None:
        self._busy.discard(worker)
        worker.kill()
        self._dead.append(worker)
        for dead in list(self._dead):  # reap without waiting; a killed process exits at once
            if not dead.process.is_alive():
                dead.reap()
                self._dead.remove(dead)
        if not self.closed:
            self._idle.append(self._spawn())

    async def call(
        self, fn: Callable[[], Any], on_progress: Callable[[dict[str, Any]], None] | None = None
    ) -> Any:
        """``fn()`` in a worker process. Cancelling the awaiting task kills that worker (and
        starts a fresh one); a worker that dies raises :class:`EngineUnavailableError`. The
        progress ``fn`` reports through :func:`engine_progress` goes to ``on_progress`` (on
        the event loop; its failures are ignored)."""
        from app.errors import EngineUnavailableError

        if self.closed:
            raise EngineUnavailableError("the service is stopping; please retry")
        loop = asyncio.get_running_loop()
        if not self._idle:  # the caller bounds concurrency (EngineRunner); never more than size
            self._idle.append(self._spawn())
        worker = self._idle.pop()
        self._busy.add(worker)
        try:
            await loop.run_in_executor(self._io, worker.conn.send, (fn, on_progress is not None))
            while True:
                status, value = await loop.run_in_executor(self._io, worker.conn.recv)
                if status != "progress":
                    break
                if on_progress is not None:
                    with contextlib.suppress(Exception):
                        on_progress(value)
        except asyncio.CancelledError:
            self._retire(worker)
            raise
        except (EOFError, OSError):
            self._retire(worker)
            raise EngineUnavailableError(
                "an engine worker stopped unexpectedly; it was restarted, please retry"
            ) from None
        except BaseException:
            self._retire(worker)
            raise
        self._busy.discard(worker)
        self._idle.append(worker)
        if status == "err":
            raise value
        return value

    def kill_running(self) -> int:
        """Kill every worker computing a call now (their callers see the call fail); the
        number killed. Used when the shutdown grace period ends."""
        busy = list(self._busy)
        for worker in busy:
            worker.kill()
        return len(busy)

    def close(self) -> None:
        """Kill every worker and wait for them to exit (idempotent)."""
        self.closed = True
        workers = [*self._idle, *self._busy, *self._dead]
        for worker in workers:
            worker.kill()
        for worker in workers:
            worker.reap(2.0)
        self._idle.clear()
        self._busy.clear()
        self._dead.clear()
        self._io.shutdown(wait=False, cancel_futures=True)
