"""Strict JSON out: what vaplan writes or sends is valid JSON, never ``NaN`` or ``Infinity``."""

from __future__ import annotations

import json
import math
from typing import Any

__all__ = ["finite", "dumps"]


def finite(obj: Any) -> Any:
    """``obj`` with every non-finite float replaced by ``None`` (JSON has no Infinity or NaN)."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: finite(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [finite(v) for v in obj]
    return obj


def dumps(obj: Any, *, indent: int | None = None, **options: Any) -> str:
    """``json.dumps`` that turns non-finite numbers into ``null`` instead of writing ``NaN``.

    >>> dumps({"a": float("nan"), "b": [1.5, float("inf")]})
    '{"a": null, "b": [1.5, null]}'
    """
    try:
        return json.dumps(obj, indent=indent, allow_nan=False, **options)
    except ValueError:
        return json.dumps(finite(obj), indent=indent, allow_nan=False, **options)
