"""JSON helpers shared by every writer of JSON results."""

from __future__ import annotations

import math
from typing import Any

__all__ = ["json_safe"]


def json_safe(v: Any) -> Any:
    """NaN and infinities as None (JSON has no NaN), recursively through dicts and lists."""
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, dict):
        return {k: json_safe(x) for k, x in v.items()}
    if isinstance(v, list):
        return [json_safe(x) for x in v]
    return v
