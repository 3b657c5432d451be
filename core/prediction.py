"""Predicted accuracy before measuring: the Cramér–Rao RMS TCP error after calibration
(CONVENTIONS.md, "Predicted accuracy"), rigid or with joint compliances under payloads."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from core.compliance import compliant_stacked_jacobian, is_compliance, model_loads
from core.jacobian import error_propagation, pose_jacobian
from core.measurement_set import MeasurementSet
from core.measurements import Noise, check_kinds, row_layout
from core.observability import predicted_rms_mm
from core.robot import RobotModel


def predicted_tcp_rms_mm(
    model: RobotModel,
    measurements: MeasurementSet | tuple[np.ndarray, np.ndarray],
    parameters: Sequence[str],
    noise: Noise,
    q_eval_deg: np.ndarray,
    eval_payload_kg: float | Sequence[float] | np.ndarray = 0.0,
) -> float:
    """Cramér–Rao prediction of the RMS TCP position error (mm) after calibration
    (CONVENTIONS.md): ``sqrt(mean_j trace(J_j C J_jᵀ))``, ``C = (E_wᵀE_w)⁻¹`` from the measured
    poses (whitened by ``noise``) and J_j the position blocks at ``q_eval_deg`` (P, n), both for
    ``parameters`` at ``model``.

    With ``j{i}.compliance`` among ``parameters`` (or a compliant ``model``), both are taken
    under the payloads (the measurements' ``payload_kg``; ``eval_payload_kg`` at the evaluation
    poses, one number or P), with the compliance columns of core.compliance."""
    payload: Any = None
    com: Any = None
    if isinstance(measurements, MeasurementSet):
        q, kinds = measurements.q_deg, measurements.kinds
        if measurements.has_payload:
            payload, com = measurements.payload_kg, measurements.payload_com_mm
    else:
        q, kinds = measurements
    names = list(parameters)
    compliant = model.has_compliance or any(is_compliance(n) for n in names)
    if not compliant:
        e_w = error_propagation(model, q, kinds, names, noise).E
        j_eval, _ = pose_jacobian(model, q_eval_deg, names, orientation=False)
        return predicted_rms_mm(e_w, j_eval)
    q = model.check_q(q)
    kinds_arr = check_kinds(kinds, q.shape[0])
    row_pose, row_comp = row_layout(kinds_arr)
    c = model.compliance_rad()
    loads = model_loads(
        model, 0.0 if payload is None else payload, q.shape[0], None if payload is None else com
    )
    e_w = compliant_stacked_jacobian(
        model, q, c, loads, names, row_pose, row_comp, noise.row_sigma(row_comp)
    )
    q_eval = model.check_q(q_eval_deg, where="q_eval")
    eval_loads = model_loads(model, eval_payload_kg, q_eval.shape[0])
    p = q_eval.shape[0]
    j_rows = compliant_stacked_jacobian(
        model, q_eval, c, eval_loads, names, np.repeat(np.arange(p), 3), np.tile(np.arange(3), p)
    )
    return predicted_rms_mm(e_w, j_rows.reshape(p, 3, len(names)))
