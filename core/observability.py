"""Observability indices of a stacked error-propagation matrix (CONVENTIONS.md), and the
Cramér–Rao prediction of post-calibration accuracy.

``O1`` is the seed's equation (16) (Borm & Menq): ``(σ_1 ··· σ_L)^(1/L) / √M`` with M the number
of poses. For a fixed M, ranking by O1 is ranking by ``logdet = ln det(EᵀE)``, and scaling the
columns (``scale``) shifts both by a constant, so O1/D-optimal selection is scale-free; O2–O5
depend on the units and on the scaling.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from core.compliance import (
    compliant_stacked_jacobian,
    is_compliance,
    model_loads,
)
from core.errors import IdentifiabilityInputError, InputError
from core.identifiability import Identifiability, IdentifiabilityError, identify
from core.jacobian import pose_blocks, stacked_jacobian
from core.measurements import Noise, check_kinds, row_layout
from core.robot import RobotModel
from core.vocabulary import Outcome

#: Singular values below this fraction of σ_1 count as zero (rank deficiency, not noise).
RANK_RTOL = 1e-12


@dataclass(frozen=True)
class Indices:
    """The indices of CONVENTIONS.md; ``singular_values`` descending (shape (L,))."""

    O1: float
    O2: float
    O3: float
    O4: float
    O5: float
    logdet: float
    singular_values: np.ndarray
    n_poses: int

    def as_dict(self) -> dict[str, float]:
        """``{"O1", "O2", "O3", "O4", "O5", "logdet"}``."""
        return {k: getattr(self, k) for k in ("O1", "O2", "O3", "O4", "O5", "logdet")}


def index_o1(singular_values: np.ndarray, n_poses: int) -> float:
    """The seed's equation (16): ``(σ_1 σ_2 ··· σ_L)^(1/L) / √M``; 0 when any σ is 0."""
    s = np.asarray(singular_values, dtype=float)
    if s.size == 0 or n_poses <= 0 or s.min() <= 0:
        return 0.0
    return float(np.exp(np.mean(np.log(s))) / math.sqrt(n_poses))


def indices_from_singular_values(singular_values: np.ndarray, n_poses: int) -> Indices:
    """All indices from the singular values (any order) of E over ``n_poses`` poses."""
    s = np.sort(np.asarray(singular_values, dtype=float))[::-1]
    if s.size == 0:
        raise InputError("E has no columns", field="singular_values")
    # Rounding-level singular values are zeros: E is rank-deficient, not barely observable.
    s = np.where(s > RANK_RTOL * s[0], s, 0.0)
    smin, smax = float(s[-1]), float(s[0])
    positive = smin > 0
    return Indices(
        O1=index_o1(s, n_poses),
        O2=smin / smax if smax > 0 else 0.0,
        O3=smin,
        O4=smin**2 / smax if smax > 0 else 0.0,
        O5=float(1.0 / np.sum(1.0 / s)) if positive else 0.0,
        logdet=float(2.0 * np.sum(np.log(s))) if positive else -math.inf,
        singular_values=s,
        n_poses=int(n_poses),
    )


def observability_indices(E: np.ndarray, n_poses: int, scale: np.ndarray | None = None) -> Indices:
    """Indices O1–O5 and logdet of E (m × L) measured over ``n_poses`` poses.

    Parameters
    ----------
    E : array, shape (m, L), identified columns only (otherwise every index is 0).
    n_poses : M, the number of poses behind the rows (O1 divides by √M).
    scale : optional array (L,): column k is multiplied by ``scale[k]`` first (e.g. the expected
        size of parameter k's error, mm or rad), which changes O2–O5 but not the O1/D ranking.
    """
    E = np.asarray(E, dtype=float)
    if E.ndim != 2:
        raise InputError(f"expected a 2-D array, got shape {E.shape}", field="E")
    if scale is not None:
        scale = np.asarray(scale, dtype=float)
        if scale.shape != (E.shape[1],) or not np.all(np.isfinite(scale)) or np.any(scale <= 0):
            raise InputError(f"expected {E.shape[1]} positive finite numbers", field="scale")
        E = E * scale[None, :]
    s = np.linalg.svd(E, compute_uv=False)
    if s.size < E.shape[1]:  # fewer rows than columns: the missing σ are 0
        s = np.concatenate([s, np.zeros(E.shape[1] - s.size)])
    return indices_from_singular_values(s, n_poses)


def logdet(E: np.ndarray) -> float:
    """``ln det(EᵀE) = 2 Σ ln σ_i``; −inf when E is rank-deficient (σ_L ≤ 1e-12 σ_1)."""
    E = np.asarray(E, dtype=float)
    s = np.linalg.svd(E, compute_uv=False)
    if s.size < E.shape[1] or s.size == 0 or s[-1] <= RANK_RTOL * s[0]:
        return -math.inf
    return float(2.0 * np.sum(np.log(s)))


def d_efficiency(logdet_value: float, upper_bound: float, n_params: int) -> float:
    """D-efficiency of a selection against an upper bound B on logdet: ``exp((logdet − B)/L)``."""
    if not math.isfinite(logdet_value):
        return 0.0
    return float(math.exp((logdet_value - upper_bound) / n_params))


def parameter_covariance(E_w: np.ndarray) -> np.ndarray:
    """``C = (E_wᵀ E_w)⁻¹`` for whitened E (units: parameter units squared), via SVD."""
    u, s, vt = np.linalg.svd(np.asarray(E_w, dtype=float), full_matrices=False)
    if s.size == 0 or s.min() <= s.max() * 1e-13:
        raise IdentifiabilityInputError(
            "the parameters are not identifiable from these rows (EᵀE singular)", field="E"
        )
    return (vt.T / s**2) @ vt


def predicted_rms_mm(E_w: np.ndarray, J_eval_position: np.ndarray) -> float:
    """Cramér–Rao prediction of the RMS TCP position error after calibration (mm).

    ``sqrt(mean_j trace(J_j C J_jᵀ))`` with ``C = (E_wᵀE_w)⁻¹`` from the whitened measured rows
    and J_j the 3 × L position block of evaluation pose j (``J_eval_position`` (P, 3, L)).
    Note the mean is over poses of the 3-D error, so this is the RMS Euclidean error.
    """
    C = parameter_covariance(E_w)
    J = np.asarray(J_eval_position, dtype=float)
    per_pose = np.einsum("pil,lk,pik->p", J, C, J)
    return float(math.sqrt(max(float(np.mean(per_pose)), 0.0)))


@dataclass(frozen=True)
class PoseAssessment(Outcome):
    """How well a pose set observes the parameters (``assess_poses``).

    Attributes
    ----------
    indices : O1–O5 and logdet of the identified columns (whitened when noise was given).
    parameters : the identified parameter names, in column order.
    identifiability : the full rank / dependency report over the candidate names.
    predicted_rms_mm : Cramér–Rao RMS TCP position error over the evaluation poses (the
        measured poses unless others were given), mm; None without noise.
    n_poses, n_rows : M and the number of stacked rows.

    Outcome fields: ``status`` is ``"converged"`` (a direct computation); ``message`` says how
    many parameters the poses identify; ``elapsed_s``.
    """

    indices: Indices
    parameters: tuple[str, ...]
    identifiability: Identifiability
    predicted_rms_mm: float | None
    n_poses: int
    n_rows: int

    @property
    def unidentifiable(self) -> tuple[str, ...]:
        """Names the poses cannot identify."""
        return self.identifiability.unidentifiable


def assess_poses(
    model: RobotModel,
    q_deg: np.ndarray,
    kinds: str | Sequence[str] = "position",
    parameters: Sequence[str] | None = None,
    noise: Noise | None = None,
    eval_q_deg: np.ndarray | None = None,
    payload_kg: Any = None,
    payload_com_mm: Any = None,
) -> PoseAssessment:
    """Identifiable parameters, indices and predicted accuracy of measuring ``q_deg`` as ``kinds``.

    Parameters
    ----------
    model : the robot (nominal).
    q_deg : array, shape (N, n), joint readings in degrees.
    kinds : one measurement kind or one per pose.
    parameters : names that must all be identified (else :class:`IdentifiabilityError`);
        default every geometric parameter, minus those these poses cannot identify.
    noise : row noise; whitens E and enables the Cramér–Rao prediction.
    eval_q_deg : poses (P, n) over which to predict the RMS error; default the measured poses.
    payload_kg, payload_com_mm : the payload at each pose (core.compliance.check_loads); with
        ``j{i}.compliance`` among ``parameters`` (or a compliant model) E has the compliance
        columns and the prediction is at the measured payloads (unloaded at ``eval_q_deg``).
    """
    start = time.perf_counter()
    names = (
        model.parameter_names()
        if parameters is None
        else model.check_parameter_names(parameters, compliance=True)
    )
    if not names:
        raise InputError("expected at least one parameter name", field="parameters")
    q = model.check_q(q_deg)
    kinds_arr = check_kinds(kinds, q.shape[0])
    row_pose, row_comp = row_layout(kinds_arr)
    sigma = None if noise is None else noise.row_sigma(row_comp)
    compliant = any(is_compliance(n) for n in names) or (
        model.has_compliance and payload_kg is not None
    )
    loads = None
    if compliant:
        loads = model_loads(
            model, 0.0 if payload_kg is None else payload_kg, q.shape[0], payload_com_mm
        )
        E_all = compliant_stacked_jacobian(
            model, q, model.compliance_rad(), loads, names, row_pose, row_comp, sigma
        )
    else:
        E_all, _ = stacked_jacobian(model, q, names, row_pose, row_comp, sigma)
    n_poses = int(q.shape[0])
    ident = identify(E_all, names)
    if parameters is not None and ident.unidentifiable:
        raise IdentifiabilityError(ident, "parameters")
    if not ident.identifiable:
        raise IdentifiabilityError(ident, "poses")
    column = {n: i for i, n in enumerate(names)}
    E = E_all[:, [column[n] for n in ident.identifiable]]
    indices = observability_indices(E, n_poses)
    predicted = None
    if noise is not None and indices.O3 > 0:
        q_eval = q if eval_q_deg is None else model.check_q(eval_q_deg, "eval_q")
        if loads is not None:
            p = q_eval.shape[0]
            eval_loads = loads if eval_q_deg is None else model_loads(model, 0.0, p)
            J_eval = compliant_stacked_jacobian(
                model,
                q_eval,
                model.compliance_rad(),
                eval_loads,
                list(ident.identifiable),
                np.repeat(np.arange(p), 3),
                np.tile(np.arange(3), p),
            ).reshape(p, 3, len(ident.identifiable))
        else:
            J_eval = pose_blocks(model, q_eval, ident.identifiable, orientation=False)[0]
        predicted = predicted_rms_mm(E, J_eval)
    return PoseAssessment(
        indices=indices,
        parameters=ident.identifiable,
        identifiability=ident,
        predicted_rms_mm=predicted,
        n_poses=n_poses,
        n_rows=int(E.shape[0]),
        status="converged",
        message=(
            f"{len(ident.identifiable)} of {len(names)} parameters identified by {n_poses}"
            f" poses ({E.shape[0]} rows)"
        ),
        elapsed_s=time.perf_counter() - start,
    )
