"""Engine calls off the event loop: a worker thread, at most ``engine_threads`` at once, each
timed into the ``observa_engine_duration_seconds`` histogram."""

from __future__ import annotations

import functools
import time
from collections.abc import Callable
from typing import Any, TypeVar

import anyio.to_thread
from anyio import CapacityLimiter

from app.metrics import Metrics

T = TypeVar("T")


class EngineRunner:
    """Runs CPU-bound engine work in threads so ``/healthz`` keeps answering meanwhile."""

    def __init__(self, threads: int, metrics: Metrics) -> None:
        self.limiter = CapacityLimiter(threads)
        self.metrics = metrics

    async def run(self, operation: str, fn: Callable[..., T], *args: Any, **kwargs: Any) -> T:
        """``fn(*args, **kwargs)`` in a worker thread; a ``ValueError`` propagates (→ 422)."""
        start = time.perf_counter()
        try:
            return await anyio.to_thread.run_sync(
                functools.partial(fn, *args, **kwargs), limiter=self.limiter
            )
        except ValueError:
            self.metrics.engine_errors.labels(operation).inc()
            raise
        finally:
            self.metrics.engine.labels(operation).observe(time.perf_counter() - start)


async def in_thread(fn: Callable[..., T], *args: Any, **kwargs: Any) -> T:
    """``fn(*args, **kwargs)`` (blocking I/O such as the store) in anyio's default thread pool."""
    return await anyio.to_thread.run_sync(functools.partial(fn, *args, **kwargs))
