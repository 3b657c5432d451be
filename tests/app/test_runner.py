"""Engine work off the event loop: worker processes (the default) and threads."""

from __future__ import annotations

import threading
import time

from core.robot import load_example

from .helpers import candidates


def test_worker_processes_serve_selections_and_422s(make_client) -> None:
    client = make_client(engine_processes=True, engine_workers=1)
    cands = candidates(client, 40, "pose")
    r = client.post(
        "/v1/selections",
        json={"robot_id": "seed", "candidates": cands, "count": 8, "method": "greedy"},
    )
    assert r.status_code == 200, r.text
    # Errors raised in the worker come back as the same 422s.
    r = client.post(
        "/v1/observability",
        json={"robot_id": "seed", "poses": cands[:2], "parameters": ["tool.z", "j6.d"]},
    )
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "parameters"]
    r = client.post(
        "/v1/selections",
        json={"robot_id": "seed", "candidates": cands, "count": 8, "parameters": ["j1.zz"]},
    )
    assert r.status_code == 422 and "j1.zz" in r.json()["detail"][0]["msg"]


def test_healthz_answers_while_the_engine_is_busy(make_client, monkeypatch) -> None:
    """A long engine call (threads mode) does not block /healthz."""
    import core.kinematics

    real = core.kinematics.tcp_frames
    started = threading.Event()

    def slow(model, q):
        started.set()
        time.sleep(1.5)
        return real(model, q)

    monkeypatch.setattr("app.routers.fk.tcp_frames", slow)
    client = make_client()
    result = {}

    def call() -> None:
        result["r"] = client.post(
            "/v1/fk", json={"robot": load_example("seed").to_dict(), "q": [[0.0] * 6]}
        )

    worker = threading.Thread(target=call)
    worker.start()
    assert started.wait(5)
    t0 = time.perf_counter()
    assert client.get("/healthz").status_code == 200
    assert time.perf_counter() - t0 < 1.0
    worker.join()
    assert result["r"].status_code == 200


def test_worker_processes_send_defects_back_as_engine_defects() -> None:
    """A non-input exception in a worker (even one pickle cannot rebuild) comes back as an
    EngineDefect with the worker's traceback; an input error comes back as itself."""
    import asyncio

    import pytest

    from app.errors import EngineDefect
    from app.metrics import Metrics
    from app.runner import EngineRunner
    from core.errors import ModelError

    from .helpers import raise_input, raise_odd

    runner = EngineRunner(1, Metrics(), processes=True)
    runner.start()
    try:
        with pytest.raises(EngineDefect) as info:
            asyncio.run(runner.run("test", raise_odd, 7))
        assert info.value.kind == "OddError" and "raise_odd" in info.value.trace
        with pytest.raises(ModelError) as bad:
            asyncio.run(runner.run("test", raise_input, "joints[1].d"))
        assert bad.value.field == "joints[1].d"
        assert runner._pool is not None  # the pool survived both
    finally:
        runner.close()
