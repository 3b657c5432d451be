"""Jobs through workers over PostgreSQL (OBSERVA_QUEUE=procrastinate): jobs/s.

Starts a throw-away PostgreSQL cluster (Unix socket, no TCP; tests/app/pg.py), one
``observa serve`` on 127.0.0.1 and ``--workers`` (2) ``observa worker`` processes, each taking
one job at a time, then submits ``--jobs`` (60) small selections (30 candidates, greedy, count
6, measuring order limited to 0.05 s) with ``Prefer: respond-async`` and prints the wall time
from the first submission to the last job done, the jobs/s, and the per-job latency p50/p95
(submitted → done). Needs the PostgreSQL server binaries (initdb, pg_ctl) and ``.[postgres]``.

Usage::

    python3 bench/distributed.py [--jobs 60] [--workers 2]
"""

from __future__ import annotations

import argparse
import os
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from datetime import datetime
from pathlib import Path

import httpx

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tests.app.pg import postgres_cluster  # noqa: E402 - the test suite's throw-away cluster


def _port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _wait(predicate, timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            if predicate():
                return
        except (httpx.HTTPError, Exception):  # noqa: BLE001 - not up yet
            pass
        time.sleep(0.2)
    raise SystemExit(f"{what} did not happen within {timeout:.0f} s")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--jobs", type=int, default=60)
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    import psycopg

    from app.distributed import libpq_url

    with postgres_cluster() as url:
        logs = Path(tempfile.mkdtemp(prefix="observa-bench-distributed-"))
        env = {
            **os.environ,
            "OBSERVA_DATABASE_URL": url,
            "OBSERVA_QUEUE": "procrastinate",
            "OBSERVA_MAX_QUEUED": str(4 * args.jobs),
            "PYTHONPATH": str(ROOT),
        }
        port = _port()
        cmd = [sys.executable, "-m", "app.cli"]
        procs = [
            subprocess.Popen(
                [*cmd, "serve", "--port", str(port), "--log-level", "warning"],
                cwd=ROOT,
                env={**env, "OBSERVA_ENGINE_PROCESSES": "0"},
                stdout=open(logs / "api.log", "wb"),  # noqa: SIM115
                stderr=subprocess.STDOUT,
            )
        ]
        client = httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=60)
        _wait(lambda: client.get("/readyz").status_code == 200, 120, "the API start")
        for k in range(args.workers):
            procs.append(
                subprocess.Popen(
                    [*cmd, "worker", "--name", f"w{k}", "--log-level", "warning"],
                    cwd=ROOT,
                    env={**env, "OBSERVA_ENGINE_WORKERS": "1"},
                    stdout=open(logs / f"w{k}.log", "wb"),  # noqa: SIM115
                    stderr=subprocess.STDOUT,
                )
            )

        def workers() -> int:
            with psycopg.connect(libpq_url(url)) as connection:
                return int(
                    connection.execute("SELECT count(*) FROM procrastinate_workers").fetchone()[0]
                )

        try:
            _wait(lambda: workers() >= args.workers, 120, "the workers' start")
            poses = client.post(
                "/v1/candidates",
                json={"robot_id": "seed", "count": 30, "measure": "pose", "seed": 1},
            ).json()["candidates"]
            body = {
                "robot_id": "seed",
                "candidates": poses,
                "count": 6,
                "method": "greedy",
                "order": {"time_limit_s": 0.05},
            }
            t0 = time.monotonic()
            ids = []
            for _ in range(args.jobs):
                r = client.post("/v1/selections", json=body, headers={"Prefer": "respond-async"})
                r.raise_for_status()
                ids.append(r.json()["id"])
            done: dict[str, dict] = {}
            while len(done) < len(ids):
                for job_id in ids:
                    if job_id not in done:
                        job = client.get(f"/v1/jobs/{job_id}").json()
                        if job["status"] in ("done", "failed", "cancelled"):
                            done[job_id] = job
                time.sleep(0.05)
            wall = time.monotonic() - t0
            failed = sum(job["status"] != "done" for job in done.values())

            def latency(job: dict) -> float:
                start = datetime.fromisoformat(job["created_at"])
                return (datetime.fromisoformat(job["finished_at"]) - start).total_seconds()

            lat = sorted(latency(j) for j in done.values())
            print(f"jobs {args.jobs}, workers {args.workers} (1 job each at once), failed {failed}")
            print(f"wall {wall:.2f} s, {args.jobs / wall:.1f} jobs/s")
            p95 = lat[int(0.95 * (len(lat) - 1))]
            print(f"latency submitted->done p50 {statistics.median(lat):.2f} s, p95 {p95:.2f} s")
        finally:
            for proc in procs:
                proc.send_signal(signal.SIGTERM)
            for proc in procs:
                try:
                    proc.wait(timeout=30)
                except subprocess.TimeoutExpired:
                    proc.kill()
            client.close()


if __name__ == "__main__":
    main()
