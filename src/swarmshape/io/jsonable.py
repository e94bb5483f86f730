"""JSON for results: numpy scalars as plain numbers, inf and NaN as ``null`` (JSON has neither)."""

from __future__ import annotations

import json

import numpy as np

__all__ = ["finite_or_null", "numpy_scalar", "to_json"]


def finite_or_null(value):
    """``value`` (nested dicts, lists, tuples) with every non-finite float replaced by ``None``."""
    if isinstance(value, dict):
        return {k: finite_or_null(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [finite_or_null(v) for v in value]
    if isinstance(value, (float, np.floating)) and not np.isfinite(value):
        return None
    return value


def numpy_scalar(value):
    """``json.dumps``' ``default``: a numpy scalar as its Python value; anything else is an error."""
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"not JSON-serialisable: {type(value).__name__}")


def to_json(value, indent=None) -> str:
    """``value`` as strict JSON text (non-finite floats as ``null``, numpy scalars as numbers)."""
    return json.dumps(finite_or_null(value), indent=indent, allow_nan=False, default=numpy_scalar)
