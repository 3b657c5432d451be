"""Service load figures: 20 concurrent clients each POST a selection over 2,000 candidates while
a prober measures ``/healthz``.

Starts ``uvicorn app.main:app`` on 127.0.0.1 (loopback only) in a subprocess with a fresh SQLite
store, waits for ``/readyz``, then prints the selection latency p50/p95/max, errors, and the
``/healthz`` latency p50/p95/max observed meanwhile. Targets: no errors; ``/healthz`` p95 under
50 ms.

Then the fairness figures: ``--queued`` (60) selections sent at once while ``/v1/fk`` is
probed every 50 ms (target: fk p95 <= 100 ms; the heavy queue is bounded, the excess answered
503), and the server's RSS (with its engine workers) before and after a burst of ``--burst``
(200) selections (peak sampled every 100 ms; ``--burst 0`` skips it). ``--background-load N``
runs N CPU-spinning processes meanwhile (a shared machine); ``--server-root`` serves another
checkout's code (A/B comparisons, e.g. a worktree of the previous commit).

Usage::

    python3 bench/service.py [--clients 20] [--candidates 2000] [--count 60] [--rounds 1]
                             [--method auto] [--time-limit 10] [--engine-workers 2] [--threads]
                             [--queued 60] [--burst 200] [--skip-load]
                             [--server-root PATH] [--background-load N]
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import httpx

ROOT = Path(__file__).resolve().parents[1]
HOST = "127.0.0.1"


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((HOST, 0))
        return int(s.getsockname()[1])


def percentile(values: list[float], p: float) -> float:
    if not values:
        return float("nan")
    ordered = sorted(values)
    k = min(len(ordered) - 1, max(0, round(p / 100 * (len(ordered) - 1))))
    return ordered[k]


def wait_ready(base: str, timeout_s: float = 60.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            if httpx.get(f"{base}/readyz", timeout=1.0).status_code == 200:
                return
        except httpx.HTTPError:
            pass
        time.sleep(0.2)
    raise RuntimeError("the service did not become ready")


def probe(base: str, stop: Any, results: Any) -> None:
    """GET /healthz every 20 ms until ``stop``; put ([(when, latency s)], errors) on ``results``."""
    latencies: list[tuple[float, float]] = []
    errors = 0
    with httpx.Client(base_url=base, timeout=5.0) as c:
        while not stop.is_set():
            t0 = time.perf_counter()
            try:
                ok = c.get("/healthz").status_code == 200
            except httpx.HTTPError:
                ok = False
            if ok:
                latencies.append((time.time(), time.perf_counter() - t0))
            else:
                errors += 1
            time.sleep(0.02)
    results.put((latencies, errors))


def rss_mb(pid: int) -> float:
    """Resident memory of ``pid`` and its child processes (engine workers), MB (Linux /proc)."""
    total = 0
    pids = [pid]
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(stat[1]) == pid:
                pids.append(int(entry.name))
    for p in pids:
        try:
            for line in Path(f"/proc/{p}/status").read_text().splitlines():
                if line.startswith("VmRSS:"):
                    total += int(line.split()[1])
        except OSError:
            continue
    return total / 1024


def fk_probe(base: str, stop: Any, results: Any) -> None:
    """POST /v1/fk (2 poses) every 50 ms until ``stop``; put [latency s] on ``results``. A
    process of its own, so the burst's client threads (JSON encoding, GIL) cannot delay it."""
    fk: list[float] = []
    with httpx.Client(base_url=base, timeout=30.0) as c:
        while not stop.is_set():
            t0 = time.perf_counter()
            try:
                r = c.post("/v1/fk", json={"robot_id": "seed", "q": [[0.0] * 6, [10.0] * 6]})
                if r.status_code == 200:
                    fk.append(time.perf_counter() - t0)
            except httpx.HTTPError:
                pass
            time.sleep(0.05)
    results.put(fk)


def heavy_burst(
    base: str, pid: int, body: dict[str, Any], n: int
) -> tuple[dict[int, int], list[float], float]:
    """``n`` selections sent at once (one thread each) while /v1/fk is probed every 50 ms
    (another process) and the service's RSS sampled every 100 ms; (status code counts, fk
    latencies s, peak RSS MB of the server and its engine workers)."""
    statuses: dict[int, int] = {}
    lock = threading.Lock()
    done = threading.Event()
    peak = [rss_mb(pid)]
    data = json.dumps(body).encode()  # encoded once: the clients' own CPU use stays small

    def one(seed: int) -> None:
        payload = data[:-1] + f', "seed": {seed}}}'.encode()
        with httpx.Client(base_url=base, timeout=600.0) as c:
            try:
                code = c.post(
                    "/v1/selections", content=payload, headers={"content-type": "application/json"}
                ).status_code
            except httpx.HTTPError:
                code = -1
        with lock:
            statuses[code] = statuses.get(code, 0) + 1

    def sample() -> None:
        while not done.wait(0.1):
            peak[0] = max(peak[0], rss_mb(pid))

    ctx = multiprocessing.get_context("spawn")
    stop, results = ctx.Event(), ctx.Queue()
    prober = ctx.Process(target=fk_probe, args=(base, stop, results))
    sampler = threading.Thread(target=sample)
    sampler.start()
    threads = [threading.Thread(target=one, args=(i,)) for i in range(n)]
    for t in threads:
        t.start()
    time.sleep(0.5)  # the queue fills first
    prober.start()
    for t in threads:
        t.join()
    stop.set()
    fk = results.get(timeout=60)
    prober.join()
    done.set()
    sampler.join()
    return statuses, fk, peak[0]


def burner(stop: Any) -> None:
    """Spin one CPU until ``stop`` (stands in for the other work of a shared machine)."""
    while not stop.is_set():
        sum(range(10_000))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--clients", type=int, default=20)
    parser.add_argument("--candidates", type=int, default=2000)
    parser.add_argument("--count", type=int, default=60)
    parser.add_argument("--rounds", type=int, default=1, help="selections per client")
    parser.add_argument("--method", default="auto")
    parser.add_argument("--time-limit", type=float, default=10.0)
    parser.add_argument("--engine-workers", type=int, default=2)
    parser.add_argument("--threads", action="store_true", help="engine in threads, not processes")
    parser.add_argument(
        "--queued", type=int, default=60, help="selections at once for the fk-behind figure"
    )
    parser.add_argument("--burst", type=int, default=200, help="heavy requests in the burst")
    parser.add_argument("--skip-load", action="store_true", help="only the fk and burst figures")
    parser.add_argument(
        "--server-root",
        type=Path,
        default=ROOT,
        help="serve the code of this checkout (A/B comparisons; default this one)",
    )
    parser.add_argument(
        "--background-load",
        type=int,
        default=0,
        help="CPU-spinning processes at nice 0 meanwhile (a shared machine's other work)",
    )
    args = parser.parse_args()

    port = free_port()
    base = f"http://{HOST}:{port}"
    tmp = tempfile.mkdtemp(prefix="observa-bench-")
    env = {
        **os.environ,
        "OBSERVA_DATABASE_URL": f"sqlite:///{tmp}/bench.db",
        "OBSERVA_ENGINE_WORKERS": str(args.engine_workers),
        "OBSERVA_ENGINE_PROCESSES": "0" if args.threads else "1",
        "OBSERVA_MAX_TIME_LIMIT_S": str(max(args.time_limit, 1.0)),
    }
    env.pop("OBSERVA_API_KEY", None)
    server = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "uvicorn",
            "app.main:app",
            "--host",
            HOST,
            "--port",
            str(port),
            "--log-level",
            "warning",
            "--no-access-log",
        ],
        cwd=args.server_root,
        env=env,
    )
    ctx = multiprocessing.get_context("spawn")
    spin = ctx.Event()
    burners = [ctx.Process(target=burner, args=(spin,)) for _ in range(args.background_load)]
    try:
        wait_ready(base)
        for b in burners:
            b.start()
        with httpx.Client(base_url=base, timeout=120.0) as c:
            r = c.post(
                "/v1/candidates",
                json={"robot_id": "seed", "count": args.candidates, "measure": "xyz", "seed": 1},
            )
            r.raise_for_status()
            candidates = r.json()["candidates"]
        body = {
            "robot_id": "seed",
            "candidates": candidates,
            "count": args.count,
            "method": args.method,
            "time_limit_s": args.time_limit,
            "noise": {"position_mm": 0.02},
        }

        latencies: list[float] = []
        errors: list[str] = []
        statuses: dict[str, int] = {}
        lock = threading.Lock()
        # The prober is its own process, so the clients' JSON work cannot delay its timing.
        stop, results = ctx.Event(), ctx.Queue()
        prober = ctx.Process(target=probe, args=(base, stop, results))

        def client(seed: int) -> None:
            with httpx.Client(base_url=base, timeout=300.0) as c:
                for k in range(args.rounds):
                    t0 = time.perf_counter()
                    try:
                        r = c.post("/v1/selections", json={**body, "seed": seed * 100 + k})
                        dt = time.perf_counter() - t0
                        with lock:
                            latencies.append(dt)
                            status = r.json().get("status", "?") if r.status_code == 200 else ""
                            statuses[status] = statuses.get(status, 0) + 1
                            if r.status_code != 200:
                                errors.append(f"{r.status_code}: {r.text[:200]}")
                    except httpx.HTTPError as exc:
                        with lock:
                            errors.append(repr(exc))

        if args.skip_load:
            return fairness(base, server.pid, body, args)
        prober.start()
        time.sleep(1.0)  # a few idle probes first
        t_start, wall_start = time.perf_counter(), time.time()
        workers = [threading.Thread(target=client, args=(i,)) for i in range(args.clients)]
        for w in workers:
            w.start()
        for w in workers:
            w.join()
        wall, wall_end = time.perf_counter() - t_start, time.time()
        stop.set()
        probes, health_errors = results.get(timeout=30)
        idle = [dt for when, dt in probes if when < wall_start]
        health = [dt for when, dt in probes if wall_start <= when <= wall_end]
        prober.join()

        n = args.clients * args.rounds
        print(
            f"observa service bench: {args.clients} clients x {args.rounds} selection(s), "
            f"{args.candidates} candidates (jig x/y/z), count {args.count}, method "
            f"{args.method}, time_limit_s {args.time_limit}, engine workers "
            f"{args.engine_workers} ({'threads' if args.threads else 'processes'}), "
            f"{os.cpu_count()} CPUs"
        )
        print(
            f"selections: {n} requests in {wall:.1f} s, errors {len(errors)}, "
            f"engine statuses {statuses}"
        )
        ms = [1000 * x for x in latencies]
        print(
            f"selection latency ms: p50 {percentile(ms, 50):.0f}  p95 {percentile(ms, 95):.0f}"
            f"  max {max(ms) if ms else float('nan'):.0f}"
        )
        hs = [1000 * x for x in health]
        print(
            f"/healthz during the load: {len(hs)} probes, errors {health_errors}, latency ms: "
            f"p50 {percentile(hs, 50):.1f}  p95 {percentile(hs, 95):.1f}  max "
            f"{max(hs) if hs else float('nan'):.1f}  (target p95 < 50)"
            f"  mean {statistics.fmean(hs) if hs else float('nan'):.1f}"
        )
        idle_ms = [1000 * x for x in idle]
        print(
            f"/healthz idle before the load: {len(idle_ms)} probes, p50 "
            f"{percentile(idle_ms, 50):.1f} ms"
        )
        for e in errors[:5]:
            print("error:", e)
        code = fairness(base, server.pid, body, args)
        return 0 if not errors and health_errors == 0 and code == 0 else 1
    finally:
        spin.set()
        for b in burners:
            b.join()
        server.terminate()
        try:
            server.wait(timeout=20)
        except subprocess.TimeoutExpired:
            server.kill()


def fairness(base: str, pid: int, body: dict[str, Any], args: argparse.Namespace) -> int:
    """The fk-behind-selections figure (target fk p95 <= 100 ms) and RSS across a burst."""
    idle = []
    with httpx.Client(base_url=base, timeout=30.0) as c:
        for _ in range(20):
            t0 = time.perf_counter()
            c.post("/v1/fk", json={"robot_id": "seed", "q": [[0.0] * 6, [10.0] * 6]})
            idle.append(1000 * (time.perf_counter() - t0))
            time.sleep(0.05)
    load = os.getloadavg()[0]
    print(
        f"fk idle: p50 {percentile(idle, 50):.1f} ms  p95 {percentile(idle, 95):.1f} ms  "
        f"(load average {load:.1f}, background load {args.background_load}, server "
        f"{args.server_root})"
    )
    statuses, fk, _ = heavy_burst(base, pid, body, args.queued)
    ms = [1000 * x for x in fk]
    print(
        f"fk behind {args.queued} selections at once: {len(ms)} fk calls, latency ms p50 "
        f"{percentile(ms, 50):.1f}  p95 {percentile(ms, 95):.1f}  max "
        f"{max(ms) if ms else float('nan'):.1f} (target p95 <= 100); selection answers "
        f"{statuses}; load average {os.getloadavg()[0]:.1f}"
    )
    if args.burst > 0:
        before = rss_mb(pid)
        answers, _, peak = heavy_burst(base, pid, body, args.burst)
        after = rss_mb(pid)
        ready = httpx.get(f"{base}/readyz", timeout=5.0).status_code
        print(
            f"burst of {args.burst} selections: answers {answers}; RSS (server + engine "
            f"workers) {before:.0f} MB before, peak {peak:.0f} MB during, {after:.0f} MB after "
            f"(+{peak - before:.0f} MB); /readyz afterwards {ready}"
        )
    return 0 if fk and percentile(ms, 95) <= 100 else 1


if __name__ == "__main__":
    raise SystemExit(main())
