"""``/v1/iso9283``: ISO 9283 test poses P1–P5 of a robot, and pose accuracy AP / repeatability
RP from repeated measurements before and after compensation (core.iso9283)."""

from __future__ import annotations

import math
from dataclasses import asdict
from typing import Any

import numpy as np
from fastapi import APIRouter

from app.deps import RunnerDep, StoreDep, resolve_robot
from app.errors import InputError, at
from app.schemas.iso9283 import (
    IsoPosesRequest,
    IsoPosesResponse,
    PoseCycles,
    ResultsRequest,
    ResultsResponse,
)
from core.iso9283 import iso_test_poses, pose_accuracy

router = APIRouter(prefix="/v1/iso9283", tags=["iso9283"])
_FRAME = ("x", "y", "z", "rx", "ry", "rz")


@router.post("/poses", response_model=IsoPosesResponse, summary="ISO 9283 test poses")
async def iso_poses(body: IsoPosesRequest, store: StoreDep, runner: RunnerDep) -> dict:
    """The largest cube in the working space (edges along the base axes), its diagonal plane
    C1–C2–C7–C8, and P1 (centre) … P5 (10 % of the diagonal from the corners) with joint
    readings reaching them."""
    model = await resolve_robot(body, store)
    with at():
        res = await runner.run(
            "iso9283",
            iso_test_poses,
            model,
            seed=body.seed,
            box_min_mm=None if body.box is None else body.box.min,
            box_max_mm=None if body.box is None else body.box.max,
        )
    return {
        "cube_min_mm": res.cube_min_mm.tolist(),
        "edge_mm": float(res.edge_mm),
        "plane_corners_mm": res.plane_corners_mm.tolist(),
        "poses": [
            {
                "name": f"P{i + 1}",
                "frame": dict(zip(_FRAME, res.frames[i].tolist(), strict=True)),
                "q": res.q_deg[i].tolist(),
                "reachable": bool(res.reachable[i]),
            }
            for i in range(res.frames.shape[0])
        ],
        "status": res.status,
        "message": res.message,
        "warnings": list(res.warnings),
    }


def _arrays(items: list[PoseCycles], where: str) -> tuple[np.ndarray, np.ndarray]:
    widths = {len(p.commanded) for p in items} | {len(a) for p in items for a in p.attained}
    if widths - {3, 6} or len(widths) != 1:
        raise InputError(
            ("body", where),
            "every commanded and attained pose needs the same width: 3 (x, y, z) or 6 "
            "(x, y, z, rx, ry, rz)",
        )
    if len({len(p.attained) for p in items}) != 1:
        raise InputError(("body", where), "every pose needs the same number of cycles")
    return np.array([p.commanded for p in items]), np.array([p.attained for p in items])


def _out(res: Any) -> list[dict[str, Any]]:
    return [
        {k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in asdict(p).items()}
        for p in res.poses
    ]


@router.post("/results", response_model=ResultsResponse, summary="ISO 9283 AP and RP")
async def results(body: ResultsRequest) -> dict:
    """Pose accuracy AP and repeatability RP (ISO 9283 §7.2) of each commanded pose from its
    n attained poses, before and after compensation."""
    with at("before"):
        before = pose_accuracy(*_arrays(body.before, "before"))
    after = None
    if body.after:
        with at("after"):
            after = pose_accuracy(*_arrays(body.after, "after"))
    warnings = list(before.warnings) + ([] if after is None else list(after.warnings))
    return {
        "before": _out(before),
        "after": None if after is None else _out(after),
        "warnings": list(dict.fromkeys(warnings)),
    }
