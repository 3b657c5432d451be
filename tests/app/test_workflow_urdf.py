"""Acceptance: the whole job over HTTP for a 6R arm on a linear track and a URDF 7-DoF arm.

candidates → selection → position measurements (σ 0.02 mm) simulated on a perturbed 'real'
robot (core.simulation; the test's world) → calibration → the exported URDF of the calibrated
robot, read by an independent URDF implementation (pytransform3d), is ≥ 20× closer to the real
robot than the nominal model and within 1.5× of the Cramér–Rao prediction.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from pytransform3d.urdf import UrdfTransformManager

from core.kinematics import tcp_positions
from core.measurements import Noise
from core.robot import load_example
from core.simulation import simulate_measurements
from core.urdf import MEASUREMENT_LINK, TCP_LINK

NOISE_MM = 0.02
#: Ratio of nominal to calibrated error the job must reach, and the allowed distance to the
#: Cramér–Rao prediction (either way).
MIN_IMPROVEMENT, CRAMER_RAO_FACTOR = 20.0, 1.5


def _urdf_positions(document: str, model, q: np.ndarray) -> np.ndarray:
    """TCP positions (mm) of ``observa_tcp`` in ``observa_measurement`` by pytransform3d."""
    tm = UrdfTransformManager()
    tm.load_urdf(document)
    out = []
    for row in q:
        for joint, value in zip(model.joints, row, strict=True):
            tm.set_joint(joint.name, value / 1000.0 if joint.prismatic else math.radians(value))
        out.append(tm.get_transform(TCP_LINK, MEASUREMENT_LINK)[:3, 3] * 1000.0)
    return np.array(out)


def _rms(d: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum(d**2, axis=1))))


@pytest.mark.parametrize("robot_id, count", [("puma560_track", 80), ("iiwa14", 80)])
def test_whole_job_over_http_for_urdf_robots(client, robot_id, count) -> None:
    nominal, real = load_example(robot_id), load_example(robot_id, "real")
    r = client.post(
        "/v1/candidates",
        json={"robot_id": robot_id, "count": 600, "measure": "position", "seed": 3},
    )
    assert r.status_code == 200, r.text
    cands = r.json()["candidates"]
    r = client.post(
        "/v1/selections",
        json={
            "robot_id": robot_id,
            "candidates": cands,
            "count": count,
            "method": "greedy",
            "seed": 1,
            "noise": {"position_mm": NOISE_MM},
        },
    )
    assert r.status_code == 200, r.text
    by_id = {c["id"]: c for c in cands}
    poses = [by_id[i] for i in r.json()["selected"]]
    q = np.array([p["q"] for p in poses])

    sim = simulate_measurements(real, q, "position", noise=Noise(position_mm=NOISE_MM), seed=5)
    meas = [
        {"q": p["q"], "measure": "position", "value": sim.value_list(i)}
        for i, p in enumerate(poses)
    ]
    r = client.post(
        "/v1/calibrations",
        json={"robot_id": robot_id, "measurements": meas, "noise": {"position_mm": NOISE_MM}},
    )
    assert r.status_code == 200, r.text
    cal = r.json()
    assert cal["robot"]["convention"] == "urdf"
    r = client.post(
        "/v1/observability",
        json={
            "robot_id": robot_id,
            "poses": [{"q": p["q"], "measure": "position"} for p in poses],
            "noise": {"position_mm": NOISE_MM},
        },
    )
    assert r.status_code == 200, r.text
    predicted = r.json()["predicted_rms_mm"]

    r = client.get(f"/v1/robots/{cal['robot_id']}/urdf")
    assert r.status_code == 200 and r.headers["content-type"].startswith("application/xml")
    exported = r.text
    assert f'name="{nominal.urdf.tip_link}"' in exported  # the document's own links are kept

    # Cramér–Rao: the true TCP error over the measured poses, against its prediction.
    achieved = _rms(_urdf_positions(exported, nominal, q) - tcp_positions(real, q))
    assert predicted / CRAMER_RAO_FACTOR < achieved < CRAMER_RAO_FACTOR * predicted, (
        achieved,
        predicted,
    )
    # Fresh poses within the limits: the nominal model is far off, the exported URDF is not.
    limits = nominal.joint_limits_deg()
    fresh = np.random.default_rng(17).uniform(limits[:, 0], limits[:, 1], (100, nominal.n_joints))
    before = _rms(tcp_positions(nominal, fresh) - tcp_positions(real, fresh))
    after = _rms(_urdf_positions(exported, nominal, fresh) - tcp_positions(real, fresh))
    assert before > MIN_IMPROVEMENT * after, (before, after)
