"""One conversion of results to plain JSON values, shared by every report and summary."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = ["jsonable", "round_sig"]


def round_sig(v: Any, sig: int) -> float | None:
    """``v`` as a float rounded to ``sig`` significant digits; None for NaN, inf or None."""
    if v is None:
        return None
    v = float(v)
    if not math.isfinite(v):
        return None
    return 0.0 if v == 0 else float(f"{v:.{sig}g}")


def jsonable(v: Any, *, drop_private: bool = False, max_array: int | None = None,
             sig: int | None = None) -> Any:
    """``v`` as plain JSON values, recursively: NaN and inf become None, numpy scalars Python
    numbers, tuples and arrays lists, dict keys strings, anything else its ``str``.

    ``drop_private`` leaves out dict entries whose key starts with ``_`` (traces kept beside the
    figures for plotting); an array larger than ``max_array`` elements becomes ``"array(shape)"``;
    ``sig``: floats rounded to that many significant digits (:func:`round_sig`; the HTML report's
    data).
    """
    kw = {"drop_private": drop_private, "max_array": max_array, "sig": sig}
    if isinstance(v, dict):
        return {str(k): jsonable(x, **kw)
                for k, x in v.items() if not (drop_private and str(k).startswith("_"))}
    if isinstance(v, (list, tuple)):
        return [jsonable(x, **kw) for x in v]
    if isinstance(v, np.ndarray):
        if max_array is not None and v.size > max_array:
            return f"array{v.shape}"
        return jsonable(v.tolist(), **kw)
    if isinstance(v, (bool, np.bool_)):
        return bool(v)
    if isinstance(v, (int, np.integer)):
        return int(v)
    if isinstance(v, (float, np.floating)):
        if sig is not None:
            return round_sig(v, sig)
        f = float(v)
        return f if math.isfinite(f) else None
    if isinstance(v, str) or v is None:
        return v
    return str(v)
