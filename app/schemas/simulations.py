"""``/v1/simulations``: measurements of a simulated "real" robot, to try the calibration without
a robot (core.simulation)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, Field, model_validator

from app.schemas.calibrations import Measurement
from app.schemas.common import (
    EXAMPLE_Q,
    Identifier,
    Noise,
    Number,
    Pose,
    Robot,
    RobotRef,
    Strict,
    with_example,
)
from app.schemas.limits import AllowOutsideLimits
from core.measurement_set import MeasurementSet
from core.robot import RobotModel


def _example() -> dict[str, Any]:
    return {
        "robot_id": "seed",
        "perturbation": {"length_mm": 0.5, "angle_deg": 0.05, "seed": 1},
        "poses": [
            {"id": f"p{i}", "q": list(q), "measure": "position"} for i, q in enumerate(EXAMPLE_Q)
        ],
        "noise": {"position_mm": 0.02, "orientation_deg": 0.01},
        "seed": 2,
    }


class Perturbation(Strict):
    """A "real" robot drawn around the nominal one: every geometric parameter shifted by
    N(0, σ²), σ = ``length_mm`` for lengths and ``angle_deg`` for angles."""

    length_mm: Number = Field(0.5, ge=0, le=1e3, description="σ of each length shift, mm.")
    angle_deg: Number = Field(0.05, ge=0, le=10, description="σ of each angle shift, degrees.")
    seed: int | None = Field(0, ge=0, le=2**63 - 1, description="Random seed of the draw.")


class GrossErrors(Strict):
    """Gross errors (blunders) added to some measurements: the robust loss's test."""

    count: int = Field(ge=0, le=1_000_000, description="Measurements given a gross error.")
    size_mm: Number = Field(
        2.0,
        gt=0,
        le=1e4,
        description="Its size, mm (x/y/z: ±size; position/pose: a random"
        " direction of that length).",
    )


class SimulationRequest(RobotRef):
    """The nominal robot, the "real" one, where to measure, and how noisy the measuring is."""

    model_config = with_example(_example)

    real: Robot | None = Field(None, description="The 'real' robot, inline.")
    real_robot_id: Identifier | None = Field(None, description="Id of a stored 'real' robot.")
    perturbation: Perturbation | None = Field(
        None,
        description="Draw the 'real' robot around the nominal. Default, when none of 'real',"
        " 'real_robot_id', 'perturbation' is given: the built-in example's 'real' variant"
        " (robot_id 'seed', 'puma560' or 'ur10').",
    )
    poses: list[Pose] | None = Field(None, min_length=1, description="Where to measure.")
    selection_id: Identifier | None = Field(
        None, description="Or: measure the poses of a stored selection, in its measuring order."
    )
    noise: Noise | None = Field(
        None, description="σ of the simulated measuring (mm, degrees); omitted: noise-free."
    )
    gross_errors: GrossErrors | None = Field(None, description="Optional blunders.")
    seed: int | None = Field(
        0, ge=0, le=2**63 - 1, description="Random seed of the noise and the blunders."
    )
    allow_outside_limits: AllowOutsideLimits = False
    format: Literal["json", "csv"] = Field(
        "json",
        description="'json': the measurements as POST /v1/calibrations takes them; 'csv': the"
        " measuring plan filled in, as POST /v1/calibrations/csv takes it (text/csv).",
    )

    @model_validator(mode="after")
    def _one_of_each(self) -> SimulationRequest:
        reals = [self.real, self.real_robot_id, self.perturbation]
        if sum(r is not None for r in reals) > 1:
            raise ValueError("give at most one of 'real', 'real_robot_id' and 'perturbation'")
        if (self.poses is None) == (self.selection_id is None):
            raise ValueError("give exactly one of 'poses' and 'selection_id'")
        return self


class SimulationResponse(BaseModel):
    """Simulated measurements and the truth behind them."""

    measurements: list[Measurement] = Field(
        description="One per pose, in the poses' order: POST /v1/calibrations 'measurements'."
    )
    real: Robot = Field(description="The 'real' robot the measurements come from (the truth).")
    gross: list[str] = Field(description="Ids of the measurements given a gross error.")
    noise: Noise | None = Field(description="The noise simulated (null: noise-free).")

    @classmethod
    def from_result(
        cls,
        measurements: MeasurementSet,
        *,
        ids: Sequence[str],
        real: RobotModel,
        gross: np.ndarray,
        noise: Noise | None,
    ) -> SimulationResponse:
        """The response of simulated ``measurements`` (core.simulation) with their ``ids``, the
        ``real`` robot behind them and the ``gross`` mask (N,) of blunders."""
        items = []
        payload = measurements.payload_kg if measurements.has_payload else None
        for i in range(measurements.n_measurements):
            value = measurements.value_list(i)
            items.append(
                Measurement(
                    id=ids[i],
                    q=measurements.q_deg[i].tolist(),
                    measure=str(measurements.kinds[i]),
                    value=value[0] if len(value) == 1 else value,
                    payload_kg=float(payload[i]) if payload is not None else None,
                )
            )
        return cls(
            measurements=items,
            real=Robot.model_validate(real.to_dict()),
            gross=[ids[i] for i in np.flatnonzero(gross)],
            noise=noise,
        )
