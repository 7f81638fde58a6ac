"""Conversion of results to JSON-native types (lists, floats, ints, str, None)."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np


def to_json(value: Any) -> Any:
    """Recursively convert numpy arrays/scalars and dataclasses to JSON-native values.

    Non-finite floats become ``None`` (JSON has no NaN or infinity).
    """
    if isinstance(value, dict):
        return {str(k): to_json(v) for k, v in value.items()}
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        if hasattr(value, "to_dict"):
            return value.to_dict()
        return {f.name: to_json(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, np.ndarray):
        return to_json(value.tolist())
    if isinstance(value, (list, tuple)):
        return [to_json(v) for v in value]
    if isinstance(value, (np.bool_, bool)):
        return bool(value)
    if isinstance(value, (np.integer, int)):
        return int(value)
    if isinstance(value, (np.floating, float)):
        f = float(value)
        return f if math.isfinite(f) else None
    if isinstance(value, np.str_):
        return str(value)
    return value
