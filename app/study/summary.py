"""The study's summary: per subset size, how O1 ranks the error left after calibration.

Spearman rank correlations of O1 against the actual and the predicted RMS, medians of the top
and bottom O1 deciles, the best random subset and the product's selection, and the checks the
seed's claims make of them (``checks``); every value plain JSON (non-finite numbers → null).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np
from scipy.stats import spearmanr

if TYPE_CHECKING:
    from app.study.results import StudyResult

#: Fewest finite pairs a Spearman correlation is reported for (None below).
MIN_SPEARMAN_PAIRS = 3
#: The deciles compared: a tenth of the identifying random subsets (at least one).
DECILE = 10


def jsonable(value: Any) -> Any:
    """Dataclasses, numpy scalars and arrays as plain JSON values (non-finite → None)."""
    if value is None or isinstance(value, (str, bool)):
        return value
    if hasattr(value, "__dataclass_fields__"):
        return {k: jsonable(getattr(value, k)) for k in value.__dataclass_fields__}
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple, np.ndarray)):
        return [jsonable(v) for v in np.asarray(value, dtype=object).tolist()]
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(float(value)) else None
    return str(value)


def _spearman(a: np.ndarray, b: np.ndarray) -> float | None:
    """Spearman's rank correlation over the pairs where both are finite (None if too few)."""
    ok = np.isfinite(a) & np.isfinite(b)
    if ok.sum() < MIN_SPEARMAN_PAIRS:
        return None
    return float(spearmanr(a[ok], b[ok]).statistic)


def study_summary(result: StudyResult) -> dict[str, Any]:
    """The summary JSON (the ``app.study`` docstring defines each measure)."""
    per_size = []
    for sr in result.sizes:
        r = sr.random
        ok = np.isfinite(r.o1) & (r.o1 > 0)
        order = np.flatnonzero(ok)[np.argsort(r.o1[ok])]
        n_dec = max(1, len(order) // DECILE)
        bottom, top = order[:n_dec], order[-n_dec:]
        sel_o1 = float(sr.selected.o1[0])
        sel_pred = float(sr.selected.predicted_rms_mm[0])
        best_o1 = float(r.o1[ok].max())
        pred_p10 = float(np.percentile(r.predicted_rms_mm[ok], 10))
        entry = {
            "M": sr.size,
            "draws": int(len(r.o1)),
            "o1_min": float(r.o1[ok].min()),
            "o1_median": float(np.median(r.o1[ok])),
            "o1_max": best_o1,
            "spearman_o1_rms": _spearman(r.o1[ok], r.rms_mm[ok]),
            "spearman_o1_rms_first_campaign": _spearman(r.o1[ok], r.rms_first_mm[ok]),
            "spearman_o1_predicted_rms": _spearman(r.o1[ok], r.predicted_rms_mm[ok]),
            "top_decile_o1_median_rms_mm": float(np.median(r.rms_mm[top])),
            "bottom_decile_o1_median_rms_mm": float(np.median(r.rms_mm[bottom])),
            "top_decile_o1_median_predicted_rms_mm": float(np.median(r.predicted_rms_mm[top])),
            "bottom_decile_o1_median_predicted_rms_mm": float(
                np.median(r.predicted_rms_mm[bottom])
            ),
            "random_median_rms_mm": float(np.median(r.rms_mm[ok])),
            "random_best_o1": best_o1,
            "random_predicted_rms_p10_mm": pred_p10,
            "random_predicted_rms_min_mm": float(r.predicted_rms_mm[ok].min()),
            "random_rms_p10_mm": float(np.percentile(r.rms_mm[ok], 10)),
            "selected": {
                "poses": [int(i) for i in sr.selected.poses[0]],
                "o1": sel_o1,
                "logdet": float(sr.selected.logdet[0]),
                "rms_mm": float(sr.selected.rms_mm[0]),
                "rms_first_mm": float(sr.selected.rms_first_mm[0]),
                "predicted_rms_mm": sel_pred,
                **jsonable(sr.selection),
            },
        }
        entry["checks"] = {
            "spearman_o1_rms_negative": (entry["spearman_o1_rms"] or 0.0) < 0,
            "spearman_o1_predicted_le_-0.8": (entry["spearman_o1_predicted_rms"] or 0.0) <= -0.8,
            "top_decile_rms_below_bottom": entry["top_decile_o1_median_rms_mm"]
            < entry["bottom_decile_o1_median_rms_mm"],
            "selected_o1_at_least_best_random": sel_o1 >= best_o1,
            "selected_predicted_below_best_random_decile": sel_pred < pred_p10,
        }
        per_size.append(entry)
    c = result.config
    return {
        "robot": result.robot,
        "config": jsonable(c),
        "pool": {
            "poses": result.pool.n_poses,
            "clusters": c.clusters,
            "cluster_size": c.cluster_size,
            "spread_deg": c.spread_deg,
            "kinds": "x, y, z cycling (one jig coordinate per pose)",
            "o1_all_poses": result.pool_o1,
            "predicted_rms_all_poses_mm": result.pool_predicted_rms_mm,
            "rms_all_poses_mm": result.pool_rms_mm,
            "nominal_rms_mm": result.nominal_rms_mm,
        },
        "parameters": list(result.parameters),
        "unidentifiable": list(result.unidentifiable),
        "rms_definition": (
            "sqrt(mean over all pool poses of |p_calibrated(q) - p_real(q)|^2), mm (Euclidean "
            "TCP position error against the real robot, noise-free); rms_mm is the root mean "
            f"square over {c.repeats} independent measurement campaigns of the pool, "
            "rms_first_mm the first campaign only"
        ),
        "predicted_rms_definition": (
            "Cramer-Rao: sqrt(mean_j trace(J_j C J_j^T)), C = (E_w^T E_w)^-1 of the subset's "
            "whitened rows at the nominal model, j over all pool poses"
        ),
        "sizes": per_size,
        "all_checks_pass": all(all(e["checks"].values()) for e in per_size),
        "elapsed_s": result.elapsed_s,
        "warnings": list(result.warnings),
    }
