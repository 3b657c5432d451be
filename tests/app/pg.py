"""A throw-away PostgreSQL cluster on a Unix socket (no TCP) for the store and distributed tests,
when the server binaries (initdb, pg_ctl) and the psycopg driver are present; the tests using it
are skipped with the reason otherwise."""

from __future__ import annotations

import os
import shutil
import subprocess
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest

INITDB, PG_CTL = shutil.which("initdb"), shutil.which("pg_ctl")


def _as_user(cmd: list[str]) -> list[str]:
    """PostgreSQL refuses to run as root: run as the 'postgres' user then."""
    if os.geteuid() == 0:
        runuser = shutil.which("runuser")
        if runuser is None:
            pytest.skip("running as root without runuser: cannot start PostgreSQL")
        return [runuser, "-u", "postgres", "--", *cmd]
    return cmd


@contextmanager
def postgres_cluster(max_connections: int = 100) -> Iterator[str]:
    """Start a cluster; its SQLAlchemy URL (``postgresql+psycopg://...?host=<socket dir>``)."""
    pytest.importorskip("psycopg", reason="psycopg not installed (pip install '.[postgres]')")
    if INITDB is None or PG_CTL is None:
        pytest.skip("PostgreSQL server binaries (initdb, pg_ctl) not found")
    root = Path(tempfile.mkdtemp(prefix="observa-pg-"))
    data, sock = root / "data", root / "sock"
    sock.mkdir()
    if os.geteuid() == 0:
        shutil.chown(root, "postgres")
        shutil.chown(sock, "postgres")
    run = {"check": True, "capture_output": True, "timeout": 120}
    subprocess.run(_as_user([INITDB, "-D", str(data), "-U", "postgres", "-A", "trust"]), **run)
    options = (
        f"-c listen_addresses='' -c unix_socket_directories={sock} -c fsync=off"
        f" -c max_connections={max_connections}"
    )
    subprocess.run(
        _as_user([PG_CTL, "-D", str(data), "-o", options, "-w", "-l", str(root / "log"), "start"]),
        **run,
    )
    try:
        yield f"postgresql+psycopg://postgres@/postgres?host={sock}"
    finally:
        subprocess.run(
            _as_user([PG_CTL, "-D", str(data), "-m", "fast", "-w", "stop"]),
            capture_output=True,
            timeout=120,
        )
        shutil.rmtree(root, ignore_errors=True)
