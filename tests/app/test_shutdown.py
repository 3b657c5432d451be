"""A served process (uvicorn on a free loopback port): a client that gives up cancels its
selection (nothing stored); SIGTERM leaves queued jobs queued, and a restart resumes them."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest
from sqlalchemy import create_engine, text

from .test_workers import ROOT, _free_port

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="signals, /proc")


def _serve(db: str, port: int) -> subprocess.Popen:
    env = {
        **os.environ,
        "OBSERVA_DATABASE_URL": db,
        "OBSERVA_ENGINE_WORKERS": "1",
        "OBSERVA_SHUTDOWN_GRACE_S": "0.05",
    }
    env.pop("OBSERVA_API_KEY", None)
    return subprocess.Popen(
        [sys.executable, "-m", "uvicorn", "app.main:app", "--host", "127.0.0.1"]
        + ["--port", str(port), "--timeout-graceful-shutdown", "10"],
        cwd=ROOT,
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )


def _ready(base: str) -> None:
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        try:
            if httpx.get(f"{base}/readyz", timeout=1).status_code == 200:
                return
        except httpx.HTTPError:
            pass
        time.sleep(0.2)
    raise AssertionError("the server did not start")


def test_abandoned_calls_and_sigterm(tmp_path: Path) -> None:
    db = f"sqlite:///{tmp_path / 'o.db'}"
    base = f"http://127.0.0.1:{_free_port()}"
    server = _serve(db, int(base.rsplit(":", 1)[1]))
    try:
        _ready(base)
        cands = httpx.post(
            f"{base}/v1/candidates",
            json={"robot_id": "seed", "count": 3000, "measure": "pose", "seed": 1},
            timeout=60,
        ).json()["candidates"]
        body = {
            "robot_id": "seed",
            "candidates": cands,
            "count": 80,
            "method": "exchange",
            "time_limit_s": 30,
        }
        with pytest.raises(httpx.TimeoutException):  # the client gives up
            httpx.post(f"{base}/v1/selections", json=body, timeout=1.0)
        time.sleep(1.0)
        assert httpx.get(f"{base}/v1/selections").json()["items"] == []
        ids = [
            httpx.post(
                f"{base}/v1/selections", json=body, headers={"Prefer": "respond-async"}
            ).json()["id"]
            for _ in range(6)
        ]
        server.send_signal(signal.SIGTERM)
        # uvicorn re-raises the signal once it has shut down cleanly (the lifespan ran).
        assert server.wait(30) in (0, -signal.SIGTERM)
        with create_engine(db).connect() as connection:
            statuses = dict(connection.execute(text("SELECT id, status FROM jobs")).all())
        assert set(statuses) == set(ids)
        assert "running" not in statuses.values() and "queued" in statuses.values()
        with create_engine(db).connect() as connection:  # only finished jobs stored results
            stored = connection.execute(text("SELECT count(*) FROM selections")).scalar()
        assert stored == list(statuses.values()).count("done")
    finally:
        if server.poll() is None:
            server.kill()
            server.wait(10)
    # A restart resumes the queued jobs (and the one interrupted at the grace period's end).
    server = _serve(db, int(base.rsplit(":", 1)[1]))
    try:
        _ready(base)
        deadline = time.monotonic() + 240
        while time.monotonic() < deadline:
            jobs = [httpx.get(f"{base}/v1/jobs/{i}").json()["status"] for i in ids]
            if all(s in ("done", "failed", "cancelled") for s in jobs):
                break
            time.sleep(0.5)
        assert jobs == ["done"] * 6, jobs
    finally:
        server.terminate()
        server.wait(30)
