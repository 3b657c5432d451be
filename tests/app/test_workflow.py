"""Acceptance: the whole job for the seed's robot through HTTP only, then a restart.

candidates → select 60 → jig measurements simulated on the 'real' robot (the test's world) →
upload → the calibrated model is as good as the engine makes it → everything readable after a
new app instance opens the same SQLite file.
"""

from __future__ import annotations

import numpy as np

from core.estimation import DEFAULT_ROBUST, calibrate
from core.measurement_set import MeasurementSet
from core.measurements import Noise
from core.robot import load_example

from .helpers import candidates, jig_measurements, model_of, position_rms

NOISE_MM = 0.02


def test_whole_job_through_http_and_restart(make_client) -> None:
    client = make_client()
    cands = candidates(client, 600, "xyz", seed=21)
    r = client.post(
        "/v1/selections",
        json={
            "robot_id": "seed",
            "candidates": cands,
            "count": 60,
            "seed": 1,
            "noise": {"position_mm": NOISE_MM},
            "time_limit_s": 20,
        },
    )
    assert r.status_code == 200, r.text
    selection = r.json()
    assert len(selection["selected"]) == 60
    by_id = {c["id"]: c for c in cands}
    poses = [by_id[i] for i in selection["selected"]]

    meas = jig_measurements(poses, NOISE_MM, seed=5)
    r = client.post(
        "/v1/calibrations",
        json={"robot_id": "seed", "measurements": meas, "noise": {"position_mm": NOISE_MM}},
    )
    assert r.status_code == 200, r.text
    cal = r.json()
    real, nominal = load_example("seed", "real"), load_example("seed")
    calibrated = model_of(cal["robot"])

    # The engine's own answer on the same data: the service adds nothing and loses nothing.
    ms = MeasurementSet.from_lists(
        [m["q"] for m in meas], [m["measure"] for m in meas], [m["value"] for m in meas]
    )
    direct = calibrate(nominal, ms, noise=Noise(position_mm=NOISE_MM), robust=DEFAULT_ROBUST)
    np.testing.assert_allclose(
        calibrated.parameter_vector(), direct.model.parameter_vector(), atol=1e-9
    )
    # Against the truth on fresh poses: tens of mm before, the noise level after.
    before, after = position_rms(nominal, real), position_rms(calibrated, real)
    assert before > 10.0
    assert after < 0.1, after
    assert cal["rms_after_mm"] < 2 * NOISE_MM

    # A new app instance on the same SQLite file reads everything back.
    restarted = make_client()
    assert restarted.get(f"/v1/selections/{selection['id']}").json() == selection
    assert restarted.get(f"/v1/calibrations/{cal['id']}").json() == cal
    robot = restarted.get(f"/v1/robots/{cal['robot_id']}").json()
    assert robot["joints"] == cal["robot"]["joints"]
    assert restarted.get("/v1/robots/seed").status_code == 200
