"""Killable engine workers: a cancelled call stops burning CPU within a second, and workers
never outlive the server (kill -9 of a served process)."""

from __future__ import annotations

import asyncio
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest

from app.metrics import Metrics
from app.runner import EngineRunner

from .helpers import burn

ROOT = Path(__file__).resolve().parents[2]
TICKS = os.sysconf("SC_CLK_TCK")


def cpu_seconds(pid: int) -> float | None:
    """utime + stime of a live process (None when it is gone or a zombie)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except (FileNotFoundError, ProcessLookupError):
        return None
    if fields[0] in ("Z", "X"):
        return None
    return (int(fields[11]) + int(fields[12])) / TICKS


def test_a_cancelled_call_stops_consuming_cpu_within_a_second() -> None:
    runner = EngineRunner(1, Metrics(), processes=True)
    runner.start()

    async def scenario() -> tuple[float | None, float | None, int]:
        pid = runner.worker_pids()[0]
        task = asyncio.ensure_future(runner.run("selection", burn, 60.0))
        start = cpu_seconds(pid) or 0.0
        for _ in range(200):  # the worker imports the engine first, then burns
            await asyncio.sleep(0.1)
            now = cpu_seconds(pid)
            if now is not None and now - start > 0.5:
                break
        task.cancel()
        with pytest.raises(asyncio.CancelledError):
            await task
        await asyncio.sleep(1.0)
        first = cpu_seconds(pid)
        await asyncio.sleep(0.5)
        return first, cpu_seconds(pid), pid

    try:
        first, later, pid = asyncio.run(scenario())
        # Gone (killed): no CPU time any more; a replacement worker took its place.
        assert first is None and later is None, (first, later)
        assert runner.worker_pids() and pid not in runner.worker_pids()
    finally:
        runner.close()


def test_a_time_limit_stops_the_worker() -> None:
    from app.errors import EngineTimeoutError

    runner = EngineRunner(1, Metrics(), processes=True)
    runner.start()
    try:
        with pytest.raises(EngineTimeoutError):
            asyncio.run(runner.run_limited("calibration", 0.5, burn, 60.0))
    finally:
        runner.close()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _children(pid: int) -> list[int]:
    out = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(stat[1]) == pid and stat[0] not in ("Z", "X"):
                out.append(int(entry.name))
    return out


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_engine_workers_die_with_a_killed_server(tmp_path: Path) -> None:
    port = _free_port()
    env = {
        **os.environ,
        "OBSERVA_DATABASE_URL": f"sqlite:///{tmp_path / 'o.db'}",
        "OBSERVA_ENGINE_WORKERS": "2",
    }
    server = subprocess.Popen(
        [sys.executable, "-m", "uvicorn", "app.main:app", "--host", "127.0.0.1", "--port"]
        + [str(port)],
        cwd=ROOT,
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        deadline = time.monotonic() + 60
        workers: list[int] = []
        while time.monotonic() < deadline:
            try:
                if httpx.get(f"http://127.0.0.1:{port}/healthz", timeout=1).status_code == 200:
                    workers = _children(server.pid)
                    if len(workers) >= 2:
                        break
            except httpx.HTTPError:
                pass
            time.sleep(0.2)
        assert len(workers) >= 2, "the server did not start its engine workers"
        time.sleep(2.0)  # mid-start-up is covered by the check of getppid after prctl
        workers = _children(server.pid)
        os.kill(server.pid, signal.SIGKILL)
        server.wait(10)
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and any(cpu_seconds(p) is not None for p in workers):
            time.sleep(0.1)
        alive = [p for p in workers if cpu_seconds(p) is not None]
        names = [Path(f"/proc/{p}/cmdline").read_bytes()[:200] for p in alive]
        assert not alive, f"orphaned engine workers: {names}"
    finally:
        if server.poll() is None:
            server.kill()


@pytest.mark.parametrize("processes", [True, False])
def test_engine_progress_reaches_the_caller_before_the_reply(processes: bool) -> None:
    from app.runner import JOB_PROGRESS
    from app.workers import engine_progress

    from .helpers import report_steps

    runner = EngineRunner(1, Metrics(), processes=processes)
    runner.start()
    seen: list[dict] = []

    async def scenario() -> int:
        token = JOB_PROGRESS.set(lambda **fields: seen.append(fields))
        try:
            return await runner.run("selection", report_steps, 5, progress=engine_progress)
        finally:
            JOB_PROGRESS.reset(token)

    try:
        assert asyncio.run(scenario()) == 5
        steps = [s for s in seen if s.get("phase") == "step"]
        # every engine report was forwarded, in order, merged with the runner's fields
        assert [s["fraction"] for s in steps] == [0.2, 0.4, 0.6, 0.8, 1.0]
        assert steps[-1]["best"] == 4.0 and steps[-1]["operation"] == "selection"
        # outside a job nobody listens: the call runs the same, nothing is sent
        assert asyncio.run(runner.run("selection", report_steps, 3, progress=engine_progress)) == 3
    finally:
        runner.close()
