"""Rainflow cycles and pseudo-damage of a signal: the one definition the iteration's records,
fatigue editing and the test schedule share.

Pseudo-damage is Miner's sum on a Basquin S-N curve with unit coefficient,
``D = sum_i n_i S_i^m``, over the rainflow cycles of the signal (``S_i`` the cycle's range in the
signal's unit, ``n_i`` 1 for a full cycle and 0.5 for a half cycle; ASTM E1049-85 counting by the
``rainflow`` package).  Only ratios of pseudo-damage mean anything (the coefficient and unit
cancel): achieved / target, edited / unedited, schedule / road.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

__all__ = ["DEFAULT_BASQUIN_EXPONENT", "rainflow_cycles", "pseudo_damage", "damage_key"]

#: The Basquin exponent m (S-N slope -1/m) used when none is given per channel: 5, the slope of
#: the S-N curves of EN 1993-1-9 (Eurocode 3, fatigue) beyond the constant-amplitude knee at
#: 5e6 cycles, where a suspension's many small cycles fall; Basquin b = -1/m = -0.2, the value
#: commonly taken for pseudo-damage of vehicle loads.  The iteration's records also give 3 and 8.
DEFAULT_BASQUIN_EXPONENT = 5.0


def rainflow_cycles(x: np.ndarray) -> np.ndarray:
    """The rainflow cycles of the 1-D signal ``x`` (n,): an array (k, 4) of range (the signal's
    unit), count (1 or 0.5), start and end sample index of each cycle (ASTM E1049-85,
    ``rainflow.extract_cycles``); (0, 4) for a signal with no reversal."""
    import rainflow

    rows = [(rng, cnt, i0, i1) for rng, _mean, cnt, i0, i1 in rainflow.extract_cycles(np.asarray(x, float))]
    return np.asarray(rows, float).reshape(-1, 4)


def pseudo_damage(x: np.ndarray, m: float | Sequence[float] = DEFAULT_BASQUIN_EXPONENT) -> float | np.ndarray:
    """Pseudo-damage ``sum n S^m`` of the 1-D signal ``x`` (n,) with Basquin exponent ``m`` (> 0),
    in the signal's unit to the power m: a float, or for a sequence of exponents an array (one
    per exponent, from one rainflow count)."""
    import rainflow

    cyc = np.asarray(rainflow.count_cycles(np.asarray(x, float)), float).reshape(-1, 2)
    if np.ndim(m) == 0:
        return float(np.sum(cyc[:, 1] * cyc[:, 0] ** m))
    return np.array([np.sum(cyc[:, 1] * cyc[:, 0] ** e) for e in m])


def damage_key(m: float) -> str:
    """The name of the pseudo-damage ratio with exponent ``m`` in the iteration's records
    (``damage_ratio``) and acceptance: ``m3``, ``m5``, ``m4.5``."""
    return f"m{float(m):g}"
