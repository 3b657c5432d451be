"""A served process (uvicorn on a free loopback port): a client that gives up cancels its
selection (its engine worker is killed, nothing stored); SIGTERM refuses the synchronous calls
waiting for a worker (503), leaves queued jobs queued and puts the running one back in the queue
after the grace period; a restart resumes them all and stores each result once.

Deterministic on a loaded machine: each step waits for a state the server shows (a call
running or waiting in ``/readyz``, a job running, an engine worker replaced), with generous
time limits, never for a fixed time.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

import httpx
import pytest
from sqlalchemy import create_engine, text

from .test_workers import ROOT, _children, _free_port, cpu_seconds

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="signals, /proc")

#: Seconds any one step may take (a loaded 2-core machine shared with test suites).
STEP_S = 300.0
T = TypeVar("T")


def _serve(db: str, port: int, log: Path) -> subprocess.Popen:
    env = {
        **os.environ,
        "OBSERVA_DATABASE_URL": db,
        "OBSERVA_ENGINE_WORKERS": "1",
        "OBSERVA_SHUTDOWN_GRACE_S": "0.05",
    }
    env.pop("OBSERVA_API_KEY", None)
    return subprocess.Popen(
        [sys.executable, "-m", "uvicorn", "app.main:app", "--host", "127.0.0.1"]
        + ["--port", str(port), "--timeout-graceful-shutdown", "30"],
        cwd=ROOT,
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=log.open("ab"),
    )


def _until(observe: Callable[[], T | None], what: str, log: Path) -> T:
    """The first non-None value of ``observe()`` (polled), or fail naming ``what``."""
    deadline = time.monotonic() + STEP_S
    while time.monotonic() < deadline:
        try:
            value = observe()
        except httpx.HTTPError:
            value = None
        if value is not None:
            return value
        time.sleep(0.1)
    tail = log.read_text(errors="replace")[-3000:] if log.exists() else ""
    raise AssertionError(f"not within {STEP_S:g} s: {what}\nserver log:\n{tail}")


def _ready(base: str) -> bool | None:
    return httpx.get(f"{base}/readyz", timeout=5).status_code == 200 or None


def _status(base: str, job_id: str) -> str:
    return httpx.get(f"{base}/v1/jobs/{job_id}", timeout=STEP_S).json()["status"]


def _finished(base: str, ids: list[str]) -> list[str] | None:
    statuses = [_status(base, i) for i in ids]
    return statuses if all(s in ("done", "failed", "cancelled") for s in statuses) else None


def _queue(base: str) -> dict[str, int]:
    return httpx.get(f"{base}/readyz", timeout=30).json()["queue"]


def _engine_workers(pid: int) -> set[int]:
    """The server's engine worker processes (spawned children, not the resource tracker)."""
    found = set()
    for child in _children(pid):
        try:
            cmdline = Path(f"/proc/{child}/cmdline").read_bytes()
        except OSError:
            continue
        if b"spawn_main" in cmdline and b"resource_tracker" not in cmdline:
            found.add(child)
    return found


def _raw_post(port: int, path: str, body: dict[str, Any]) -> socket.socket:
    """A POST sent in full on a raw socket, so the test decides when the client goes away."""
    data = json.dumps(body).encode()
    s = socket.create_connection(("127.0.0.1", port), timeout=STEP_S)
    s.sendall(
        f"POST {path} HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/json\r\n"
        f"Content-Length: {len(data)}\r\n\r\n".encode()
        + data
    )
    return s


def test_abandoned_calls_and_sigterm(tmp_path: Path) -> None:
    db = f"sqlite:///{tmp_path / 'o.db'}"
    log = tmp_path / "server.log"
    port = _free_port()
    base = f"http://127.0.0.1:{port}"
    server = _serve(db, port, log)
    try:
        _until(lambda: _ready(base), "ready", log)
        workers = _until(lambda: _engine_workers(server.pid) or None, "an engine worker", log)
        cands = httpx.post(
            f"{base}/v1/candidates",
            json={"robot_id": "seed", "count": 3000, "measure": "pose", "seed": 1},
            timeout=STEP_S,
        ).json()["candidates"]
        long = {
            "robot_id": "seed",
            "candidates": cands,
            "count": 80,
            "method": "exchange",
            "time_limit_s": 30,
        }
        # A client gives up while its selection computes: the worker is killed, nothing stored.
        client = _raw_post(port, "/v1/selections", long)
        _until(lambda: _queue(base)["running"] == 1 or None, "the selection running", log)
        client.close()
        _until(
            lambda: (
                (_queue(base)["running"] == 0 and not workers & _engine_workers(server.pid)) or None
            ),
            "the abandoned selection's worker killed",
            log,
        )
        assert httpx.get(f"{base}/v1/selections", timeout=STEP_S).json()["items"] == []
        assert all(cpu_seconds(p) is None for p in workers)

        # Six jobs: the first long enough to be running at the signal, the others short.
        short = {**long, "count": 10, "time_limit_s": 10}
        ids = [
            httpx.post(
                f"{base}/v1/selections",
                json=body,
                headers={"Prefer": "respond-async"},
                timeout=STEP_S,
            ).json()["id"]
            for body in [long] + [short] * 5
        ]

        _until(lambda: _status(base, ids[0]) == "running" or None, "the first job running", log)
        # Two synchronous calls wait for the worker (one at the admission gate, one in the lane).
        answers: list[httpx.Response] = []

        def wait_in_line() -> None:
            answers.append(httpx.post(f"{base}/v1/selections", json=short, timeout=STEP_S))

        callers = [threading.Thread(target=wait_in_line) for _ in range(2)]
        for caller in callers:
            caller.start()
        _until(lambda: _queue(base)["waiting"] == 2 or None, "two calls waiting", log)
        workers = _engine_workers(server.pid)

        server.send_signal(signal.SIGTERM)
        for caller in callers:
            caller.join(STEP_S)
        # Refused at once, not computed first (they would wait for the six jobs otherwise).
        assert [a.status_code for a in answers] == [503, 503], [a.text for a in answers]
        assert all(a.headers["retry-after"] for a in answers)
        # uvicorn re-raises the signal once it has shut down cleanly (the lifespan ran).
        code = server.wait(STEP_S)
        assert code in (0, -signal.SIGTERM), (code, log.read_text(errors="replace")[-3000:])
        _until(lambda: all(cpu_seconds(p) is None for p in workers) or None, "workers gone", log)
        with create_engine(db).connect() as connection:
            statuses = dict(connection.execute(text("SELECT id, status FROM jobs")).all())
            stored = connection.execute(text("SELECT count(*) FROM selections")).scalar()
        assert set(statuses) == set(ids)
        assert "running" not in statuses.values(), statuses
        assert list(statuses.values()).count("queued") >= 5, statuses
        assert stored == list(statuses.values()).count("done")  # only finished jobs stored
    finally:
        if server.poll() is None:
            server.kill()
            server.wait(STEP_S)

    # A restart resumes the queued jobs (and the one interrupted at the grace period's end).
    server = _serve(db, port, log)
    try:
        _until(lambda: _ready(base), "ready", log)
        jobs = _until(lambda: _finished(base, ids), "the resumed jobs finished", log)
        assert jobs == ["done"] * 6, jobs
        listed = httpx.get(f"{base}/v1/selections", timeout=STEP_S).json()["items"]
        assert len(listed) == 6  # each job's result stored once
    finally:
        server.terminate()
        server.wait(STEP_S)
