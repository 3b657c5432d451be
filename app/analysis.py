"""The API body of a pose assessment (:func:`core.observability.assess_poses`): identifiable
parameters, indices O1–O5, and with noise the Cramér–Rao predicted RMS over the same poses.
Used by ``POST /v1/observability`` and for the indices stored with a calibration."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from app.schemas.observability import ObservabilityResponse
from core.measurements import Noise
from core.observability import assess_poses
from core.robot import RobotModel


def observability(
    model: RobotModel,
    q_deg: np.ndarray,
    kinds: Sequence[str] | np.ndarray,
    parameters: Sequence[str] | None = None,
    noise: Noise | None = None,
    payload_kg: Any = None,
    payload_com_mm: Any = None,
) -> ObservabilityResponse:
    """``assess_poses`` of poses ``q_deg`` (N, n) degrees measured as ``kinds`` (under
    ``payload_kg`` when given), as the API's :class:`ObservabilityResponse`."""
    return ObservabilityResponse.from_result(
        assess_poses(
            model,
            q_deg,
            list(kinds),
            parameters,
            noise,
            payload_kg=payload_kg,
            payload_com_mm=payload_com_mm,
        )
    )
