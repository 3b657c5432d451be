"""Shared helpers of the app tests (the simulated world lives here, never in the app)."""

from __future__ import annotations

from typing import Any

import numpy as np

from core.robot import RobotModel, load_example


def candidates(client: Any, count: int, measure: str = "xyz", seed: int = 1) -> list[dict]:
    r = client.post(
        "/v1/candidates",
        json={"robot_id": "seed", "count": count, "measure": measure, "seed": seed},
    )
    assert r.status_code == 200, r.text
    return r.json()["candidates"]


def model_of(body: dict[str, Any]) -> RobotModel:
    """The core model of a Robot-shaped response (extra keys such as 'id' dropped)."""
    return RobotModel.from_dict(
        {k: body[k] for k in ("name", "convention", "joints", "base", "tool")}
    )


def jig_measurements(
    poses: list[dict], noise_mm: float, seed: int, real: RobotModel | None = None
) -> list[dict]:
    """What the cell measures on the 'real' seed robot at the poses (core.simulation)."""
    from core.measurements import Noise
    from core.simulation import simulate_measurements

    real = real or load_example("seed", "real")
    q = np.array([p["q"] for p in poses])
    kinds = [p["measure"] for p in poses]
    noise = Noise(position_mm=noise_mm, orientation_deg=0.01) if noise_mm > 0 else None
    ms = simulate_measurements(real, q, kinds, noise=noise, seed=seed)
    return [
        {"id": p.get("id", str(i)), "q": p["q"], "measure": p["measure"], "value": ms.value_list(i)}
        for i, p in enumerate(poses)
    ]


def position_rms(a: RobotModel, b: RobotModel, n: int = 300, seed: int = 11) -> float:
    """RMS TCP position distance of two models over fresh random poses within the limits, mm."""
    from core.kinematics import tcp_positions

    lim = a.joint_limits_deg()
    q = np.random.default_rng(seed).uniform(lim[:, 0], lim[:, 1], size=(n, a.n_joints))
    d = tcp_positions(a, q) - tcp_positions(b, q)
    return float(np.sqrt(np.mean(np.sum(d**2, axis=1))))


class OddError(Exception):
    """An exception whose constructor signature defeats pickle's default reconstruction."""

    def __init__(self, code: int, where: str) -> None:
        super().__init__(f"odd {code}")
        self.where = where


def raise_odd(code: int) -> None:
    """An engine stand-in with a defect (run in a worker process by the runner tests)."""
    raise OddError(code, "inside")


def raise_input(field: str) -> None:
    """An engine stand-in that rejects its input."""
    from core.errors import ModelError

    raise ModelError("expected a number", field=field)


def burn(seconds: float) -> int:
    """Spin the CPU for ``seconds`` (a stand-in for a long engine call in a worker process)."""
    import time

    end = time.monotonic() + seconds
    n = 0
    while time.monotonic() < end:
        n += 1
    return n


def report_steps(steps: int, progress: Any = None) -> int:
    """Report ``steps`` progress dicts through ``progress`` (an engine-call stand-in)."""
    for i in range(steps):
        if progress is not None:
            progress({"phase": "step", "fraction": (i + 1) / steps, "best": float(i)})
    return steps
