"""Values ready for strict JSON: JSON has no NaN or infinity, which the library uses for 'not
measured'; they are written as null."""

from __future__ import annotations

import math
from typing import Any


def json_finite(value: Any) -> Any:
    """``value`` with every NaN or infinite float replaced by None, recursively through dicts,
    lists and tuples (tuples become lists); other values unchanged."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: json_finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_finite(v) for v in value]
    return value
