"""Observability of a pose set: identifiable parameters, indices, predicted accuracy.

The composition behind ``POST /v1/observability`` (and the indices stored with a calibration):
the stacked E of the seed's eqs. (5)–(6) (:func:`core.jacobian.error_propagation`), the
identifiable set by pivoted QR (:func:`core.identifiability.identify`), the indices O1–O5 of the
identified columns (:func:`core.observability.observability_indices`) and, with noise, the
Cramér–Rao predicted RMS (:func:`core.observability.predicted_rms_mm`) over the same poses.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from app.convert import finite_or_none, indices_out
from app.errors import InputError
from core.identifiability import identify
from core.jacobian import error_propagation, pose_jacobian
from core.measurements import Noise
from core.observability import observability_indices, predicted_rms_mm
from core.robot import RobotModel


def describe_dependencies(ident: Any, limit: int = 8) -> str:
    """'j2.d (= 1·j3.d), tool.rx (no effect)' for the first ``limit`` dependent parameters."""
    parts = []
    for dep in ident.dependent[:limit]:
        if not dep.combination:
            parts.append(f"{dep.name} (no effect on these measurements)")
        else:
            combo = " + ".join(
                f"{c:.3g}·{n}" for n, c in zip(dep.combination, dep.coefficients, strict=True)
            )
            parts.append(f"{dep.name} (= {combo})")
    more = len(ident.dependent) - limit
    return ", ".join(parts) + (f" and {more} more" if more > 0 else "")


def observability(
    model: RobotModel,
    q_deg: np.ndarray,
    kinds: Sequence[str] | np.ndarray,
    parameters: Sequence[str] | None = None,
    noise: Noise | None = None,
) -> dict[str, Any]:
    """Indices and identifiable set of poses ``q_deg`` (N, n) degrees measured as ``kinds``.

    With ``parameters`` given, every one of them must be identifiable (else
    :class:`~app.errors.InputError` naming them); without, the unidentifiable ones of all
    geometric parameters are dropped and listed.
    """
    names = list(parameters) if parameters is not None else model.parameter_names()
    ep = error_propagation(model, q_deg, list(kinds), names, noise)
    ident = identify(ep.E, names)
    if parameters is not None and ident.unidentifiable:
        raise InputError(
            ("body", "parameters"),
            f"these poses cannot identify {len(ident.unidentifiable)} of the requested parameters:"
            f" {describe_dependencies(ident)}; drop them or add poses",
        )
    identified = list(ident.identifiable)
    if not identified:
        raise InputError(("body",), "these poses identify no parameter at all")
    column = {n: i for i, n in enumerate(names)}
    E = ep.E[:, [column[n] for n in identified]]
    indices = observability_indices(E, ep.n_poses)
    predicted = None
    if noise is not None and E.shape[0] >= E.shape[1]:
        J = pose_jacobian(model, q_deg, identified, orientation=False)[0]
        try:
            predicted = predicted_rms_mm(E, J)
        except ValueError:  # singular at rounding level: no prediction
            predicted = None
    return {
        "indices": indices_out(indices),
        "parameters": identified,
        "unidentifiable": list(ident.unidentifiable),
        "dependencies": [
            {
                "name": d.name,
                "combination": list(d.combination),
                "coefficients": [float(c) for c in d.coefficients],
            }
            for d in ident.dependent
        ],
        "rank": int(ident.rank),
        "n_poses": int(ep.n_poses),
        "n_rows": int(E.shape[0]),
        "singular_values": [float(s) for s in indices.singular_values],
        "predicted_rms_mm": None if predicted is None else finite_or_none(predicted),
    }
