"""Plain JSON values from numpy scalars/arrays, tuples, paths and mappings, and one JSON line."""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np


def jsonable(value: Any) -> Any:
    """Plain JSON types from numpy scalars/arrays, tuples and mappings."""
    if isinstance(value, Mapping):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return jsonable(value.tolist())
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Path):
        return str(value)
    return value


def dumps(obj: Any) -> bytes:
    """``obj`` as one compact JSON line (UTF-8, trailing newline); NaN/inf raise ValueError."""
    return (json.dumps(jsonable(obj), allow_nan=False, separators=(",", ":")) + "\n").encode()
