"""The API body of a pose assessment (:func:`core.observability.assess_poses`): identifiable
parameters, indices O1–O5, and with noise the Cramér–Rao predicted RMS over the same poses.
Used by ``POST /v1/observability`` and for the indices stored with a calibration."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from app.convert import dependencies_out, finite_or_none, indices_out
from core.measurements import Noise
from core.observability import PoseAssessment, assess_poses
from core.robot import RobotModel


def assessment_body(result: PoseAssessment) -> dict[str, Any]:
    """``ObservabilityResponse`` fields of a core ``PoseAssessment``."""
    ident = result.identifiability
    predicted = result.predicted_rms_mm
    return {
        "indices": indices_out(result.indices),
        "parameters": list(result.parameters),
        "unidentifiable": list(result.unidentifiable),
        "dependencies": dependencies_out(ident.dependent),
        "rank": int(ident.rank),
        "n_poses": int(result.n_poses),
        "n_rows": int(result.n_rows),
        "singular_values": [float(s) for s in result.indices.singular_values],
        "predicted_rms_mm": None if predicted is None else finite_or_none(predicted),
    }


def observability(
    model: RobotModel,
    q_deg: np.ndarray,
    kinds: Sequence[str] | np.ndarray,
    parameters: Sequence[str] | None = None,
    noise: Noise | None = None,
) -> dict[str, Any]:
    """``assess_poses`` of poses ``q_deg`` (N, n) degrees measured as ``kinds``, as API JSON."""
    return assessment_body(assess_poses(model, q_deg, list(kinds), parameters, noise))
