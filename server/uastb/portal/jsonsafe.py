"""JSON has no NaN or Infinity: replacing non-finite numbers in data bound for JSON (pure)."""

from __future__ import annotations

import math
from collections.abc import Callable


def replace_non_finite(value, by: Callable[[float], object]):
    """``value`` (dicts, lists, tuples, scalars) with every non-finite float ``x`` replaced by
    ``by(x)``; tuples become lists, as in JSON."""
    if isinstance(value, float) and not math.isfinite(value):
        return by(value)
    if isinstance(value, dict):
        return {k: replace_non_finite(v, by) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [replace_non_finite(v, by) for v in value]
    return value
