"""``observa serve`` against slow clients: half-sent headers are cut (many at once: the
connection cap answers 503 meanwhile, and frees up once they are cut), a late body gets 408."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest

from .test_workers import ROOT, _free_port

#: The connection cap of the served process, and half-sent connections opened at once (the
#: issue saw 900 held open indefinitely).
MAX_CONNECTIONS = 20
HALF_SENT = 60


def test_slow_headers_are_cut_and_slow_bodies_get_408(tmp_path: Path) -> None:
    port = _free_port()
    env = {
        **os.environ,
        "OBSERVA_DATABASE_URL": f"sqlite:///{tmp_path / 'o.db'}",
        "OBSERVA_ENGINE_PROCESSES": "0",
        "OBSERVA_HEADER_TIMEOUT_S": "3",
        "OBSERVA_BODY_TIMEOUT_S": "1",
        "OBSERVA_MAX_CONNECTIONS": str(MAX_CONNECTIONS),
    }
    server = subprocess.Popen(
        [sys.executable, "-m", "app.cli", "serve", "--port", str(port), "--log-level", "error"],
        cwd=ROOT,
        env=env,
    )
    try:
        deadline = time.monotonic() + 180
        while time.monotonic() < deadline:
            try:
                if httpx.get(f"http://127.0.0.1:{port}/healthz", timeout=1).status_code == 200:
                    break
            except httpx.HTTPError:
                time.sleep(0.2)
        with socket.create_connection(("127.0.0.1", port), timeout=10) as s:
            s.sendall(b"GET /healthz HTTP/1.1\r\nHost: x\r\n")  # never finished
            t0 = time.monotonic()
            assert s.recv(1024) == b""  # closed by the server
            assert time.monotonic() - t0 < 10
        held = [socket.create_connection(("127.0.0.1", port), timeout=10) for _ in range(HALF_SENT)]
        try:
            for s in held:
                s.sendall(b"GET /healthz HTTP/1.1\r\nHost: x\r\n")
            # Over the cap: a complete request meanwhile is refused, not queued behind them.
            capped = _status(port)
            t0 = time.monotonic()
            for s in held:
                assert s.recv(1024) == b""  # every one cut by the header deadline
            assert time.monotonic() - t0 < 10
        finally:
            for s in held:
                s.close()
        assert capped == 503
        assert _status(port) == 200  # the cap frees up once they are cut
        with socket.create_connection(("127.0.0.1", port), timeout=10) as s:
            s.sendall(
                b"POST /v1/fk HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\n"
                b"Content-Length: 100\r\n\r\n{"
            )
            answer = s.recv(4096)
            assert answer.startswith(b"HTTP/1.1 408"), answer[:200]
    finally:
        server.terminate()
        server.wait(30)


def _status(port: int) -> int:
    """The status of a GET /healthz on a new connection (raw, so no client-side pooling)."""
    with socket.create_connection(("127.0.0.1", port), timeout=10) as s:
        s.sendall(b"GET /healthz HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n")
        line = s.recv(64).split(b"\r\n", 1)[0]
    if not line.startswith(b"HTTP/1.1 "):
        pytest.fail(f"not an HTTP answer: {line!r}")
    return int(line.split()[1])
