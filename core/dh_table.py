"""The DH table of a DH-family robot as CSV, the form a controller's parameter sheet takes."""

from __future__ import annotations

import csv
import io

from core.errors import ModelError
from core.robot import DH_CONVENTIONS, RobotModel

#: Columns: the joint number and kind, the link parameters (mm, degrees), the limits (degrees,
#: mm for a prismatic joint; empty when unset).
DH_COLUMNS = ("joint", "type", "theta_deg", "d_mm", "a_mm", "alpha_deg", "beta_deg", "min", "max")


def dh_table_csv(model: RobotModel) -> str:
    """One row per joint (CONVENTIONS.md link conventions); ``beta_deg`` is 0 outside
    ``dh_hayati``. Raises :class:`ModelError` for a ``urdf`` robot (its model is the URDF)."""
    if model.convention not in DH_CONVENTIONS:
        raise ModelError(
            f"a {model.convention!r} robot has no DH table; export it as URDF instead",
            field="convention",
        )
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(DH_COLUMNS)
    for i, j in enumerate(model.joints, start=1):
        limits = ["" if v is None else repr(float(v)) for v in (j.min, j.max)]
        numbers = [repr(float(v)) for v in (j.theta, j.d, j.a, j.alpha, j.beta)]
        writer.writerow([f"j{i}", j.type, *numbers, *limits])
    return out.getvalue()
