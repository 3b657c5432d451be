"""The service's one NaN/∞ policy: JSON has no NaN or ±∞, so **a non-finite float in a response
is written as null** (the schemas mark such fields nullable and say when they are null).

The typed response constructors (``from_result`` classmethods in :mod:`app.schemas`) apply it
with :func:`finite_or_none` and :func:`floats`; :class:`FiniteJSONResponse`, the default
response class, applies the same rule (:func:`finite_json`) to anything else, so no response can
fail on a non-finite number.
"""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np
from fastapi.responses import JSONResponse


def finite_or_none(value: float | None) -> float | None:
    """``value`` as a float, or None when it is None, NaN or ±∞."""
    if value is None:
        return None
    value = float(value)
    return value if math.isfinite(value) else None


def floats(values: Any) -> list[Any]:
    """A nested list of floats from an array, NaN/±∞ as None."""
    arr = np.asarray(values, dtype=float)
    out = np.where(np.isfinite(arr), arr, np.nan).tolist()

    def fix(v: Any) -> Any:
        if isinstance(v, list):
            return [fix(x) for x in v]
        return None if v != v else v

    return fix(out)


def finite_json(value: Any) -> Any:
    """A copy of ``value`` with NaN and ±∞ replaced by None (dicts, lists, tuples walked)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: finite_json(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [finite_json(v) for v in value]
    return value


class FiniteJSONResponse(JSONResponse):
    """``application/json`` with NaN/∞ as null."""

    def render(self, content: Any) -> bytes:
        """Serialize; only when plain JSON fails on a non-finite float, walk and replace."""
        try:
            return super().render(content)
        except ValueError:
            return json.dumps(
                finite_json(content), ensure_ascii=False, allow_nan=False, separators=(",", ":")
            ).encode("utf-8")
