"""A running selection job reports the engine's progress (phase, best so far, bound) and a
cancelled one stops its engine worker within a second (issue 15 item 1)."""

from __future__ import annotations

import time

import pytest

from .helpers import candidates
from .test_workers import cpu_seconds

ASYNC = {"Prefer": "respond-async"}
#: Candidates and count of a selection that computes for a few seconds on this machine (greedy,
#: exchange, the first-order bound, restarts), capped by its time limit.
N_CANDIDATES = 1500
COUNT = 30
TIME_LIMIT_S = 6.0


def _big_selection(client) -> dict:
    return {
        "robot_id": "seed",
        "candidates": candidates(client, N_CANDIDATES, "position", seed=3),
        "count": COUNT,
        "method": "auto",
        "time_limit_s": TIME_LIMIT_S,
    }


def _watch(client, job_id: str, timeout: float = 90.0) -> tuple[list[dict], dict]:
    """Poll the job until it ends: the progress seen while it ran, and the final job."""
    seen: list[dict] = []
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        job = client.get(f"/v1/jobs/{job_id}").json()
        if job["status"] in ("done", "failed", "cancelled"):
            return seen, job
        if job["status"] == "running":
            seen.append(job["progress"])
        time.sleep(0.1)
    raise AssertionError(f"job {job_id} did not end in {timeout} s")


@pytest.mark.parametrize("processes", [False, True], ids=["threads", "processes"])
def test_a_running_selection_job_shows_best_and_bound_then_done(make_client, processes) -> None:
    client = make_client(engine_processes=processes, engine_workers=1)
    r = client.post("/v1/selections", json=_big_selection(client), headers=ASYNC)
    assert r.status_code == 202, r.text
    seen, job = _watch(client, r.json()["id"])
    assert job["status"] == "done", job
    engine = [p for p in seen if p.get("criterion") == "D"]
    assert engine, seen  # the engine's own reports reached the job row
    phases = {p["phase"] for p in engine}
    assert phases & {"greedy", "exchange", "bound", "restarts", "polish"}, phases
    both = [p for p in engine if p.get("best") is not None and p.get("bound") is not None]
    assert both, engine  # while running: the best ln det so far and the certified bound
    for p in both:
        assert p["bound"] >= p["best"] - 1e-9
        # the selection's best and bound stay on the job while the route orders the poses
        assert p["operation"] in ("selection", "ordering") and p["elapsed_s"] >= 0.0
        assert p["fraction"] is None or 0.0 <= p["fraction"] <= 1.0
    bests = [p["best"] for p in engine if p.get("best") is not None]
    # D: the best so far only improves (to rounding: the end value is the SVD of the rows in
    # the answer's order)
    assert all(b >= a - 1e-9 for a, b in zip(bests, bests[1:], strict=False)), bests
    final = job["progress"]
    assert final["phase"] == "done" and final["fraction"] == 1.0
    result = job["result"]
    # the job ends with the engine's last report (not the last one written): the answer's value
    assert final["best"] == pytest.approx(result["logdet"], rel=1e-9, abs=1e-9)
    assert result["logdet"] <= final["bound"] + 2e-9
    assert result["bound"]["logdet_upper"] <= bests[0] + 1e6  # sane units (ln det, not O1)


def test_a_cancelled_selection_stops_consuming_cpu_within_a_second(make_client) -> None:
    client = make_client(engine_processes=True, engine_workers=1)
    body = _big_selection(client) | {"time_limit_s": 60.0}
    pids = client.app.state.runner.worker_pids()
    assert len(pids) == 1
    pid = pids[0]
    job_id = client.post("/v1/selections", json=body, headers=ASYNC).json()["id"]
    deadline = time.monotonic() + 60.0
    while time.monotonic() < deadline:  # until the selection itself runs in the worker
        progress = client.get(f"/v1/jobs/{job_id}").json()["progress"]
        if progress.get("criterion") == "D":
            break
        time.sleep(0.1)
    else:
        raise AssertionError("the selection never reported from its worker")
    busy = cpu_seconds(pid)
    time.sleep(0.5)
    assert busy is not None and (cpu_seconds(pid) or 0.0) > busy  # it is computing
    assert client.delete(f"/v1/jobs/{job_id}").json()["status"] == "cancelled"
    time.sleep(1.0)
    first = cpu_seconds(pid)
    time.sleep(0.5)
    later = cpu_seconds(pid)
    # killed: no CPU time any more (a zombie or gone), and a fresh worker took its place
    assert first is None or first == later, (first, later)
    assert pid not in client.app.state.runner.worker_pids()
    assert client.get(f"/v1/jobs/{job_id}").json()["status"] == "cancelled"
    assert client.get("/v1/selections").json()["items"] == []
