"""The default response class: JSON in which a non-finite float (which JSON cannot carry) is
written as null instead of failing the response; the schemas mark such fields nullable."""

from __future__ import annotations

import json
import math
from typing import Any

from fastapi.responses import JSONResponse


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
