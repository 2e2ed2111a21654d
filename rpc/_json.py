"""One conversion of results to plain JSON values, shared by every report and summary."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = ["jsonable"]


def jsonable(v: Any, *, drop_private: bool = False, max_array: int | None = None) -> Any:
    """``v`` as plain JSON values, recursively: NaN and inf become None, numpy scalars Python
    numbers, tuples and arrays lists, dict keys strings, anything else its ``str``.

    ``drop_private`` leaves out dict entries whose key starts with ``_`` (traces kept beside the
    figures for plotting); an array larger than ``max_array`` elements becomes ``"array(shape)"``.
    """
    if isinstance(v, dict):
        return {str(k): jsonable(x, drop_private=drop_private, max_array=max_array)
                for k, x in v.items() if not (drop_private and str(k).startswith("_"))}
    if isinstance(v, (list, tuple)):
        return [jsonable(x, drop_private=drop_private, max_array=max_array) for x in v]
    if isinstance(v, np.ndarray):
        if max_array is not None and v.size > max_array:
            return f"array{v.shape}"
        return jsonable(v.tolist(), drop_private=drop_private, max_array=max_array)
    if isinstance(v, (bool, np.bool_)):
        return bool(v)
    if isinstance(v, (int, np.integer)):
        return int(v)
    if isinstance(v, (float, np.floating)):
        f = float(v)
        return f if math.isfinite(f) else None
    if isinstance(v, str) or v is None:
        return v
    return str(v)
