"""Unit-carrying string parsers: speeds, lengths, roughness (IRI), frequency bands, percentages.

The command line and the campaign files state quantities as text with a unit
("55mph", "500m", "170in/mi", "0.5-50Hz", "2%").  These helpers turn such text
into SI values (m/s, m), into IRI in m/km, into a band in Hz or into a
percentage, and refuse anything else with a ``ValueError``.  This is the one
place that parses such text; ``plant.road`` re-exports the road parsers and
``rpc.identify`` re-exports :func:`parse_band`.
"""

from __future__ import annotations

import math
import re

from .errors import ToolkitError

__all__ = [
    "IN_PER_MILE_PER_M_PER_KM",
    "QuantityError",
    "parse_speed",
    "parse_length",
    "parse_iri",
    "parse_band",
    "parse_percent",
    "parse_tolerance",
    "check_road_iri",
    "MAX_ROAD_IRI_M_PER_KM",
    "parse_level",
    "LEVEL_UNITS",
]

#: Above this IRI (m/km) a "road" is not a road: unpaved, badly damaged roads reach 15-25 m/km;
#: a larger figure is a unit mistake (a profile in mm read as m gives 1000 x the IRI).
MAX_ROAD_IRI_M_PER_KM: float = 50.0

#: 1 m/km of IRI expressed in in/mile: 1e-3 m/m x 63 360 in/mile.
IN_PER_MILE_PER_M_PER_KM: float = 63.36

_NUMBER = r"([+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?)"
_PATTERN = re.compile(r"^\s*" + _NUMBER + r"\s*([A-Za-z/ ]*?)\s*$")

# unit text (lower case, spaces removed) -> factor to SI
_SPEED_UNITS = {
    "m/s": 1.0, "mps": 1.0,
    "km/h": 1.0 / 3.6, "kmh": 1.0 / 3.6, "kph": 1.0 / 3.6, "km/hr": 1.0 / 3.6,
    "mph": 0.44704, "mi/h": 0.44704, "mi/hr": 0.44704,
}
_LENGTH_UNITS = {
    "m": 1.0, "km": 1000.0, "cm": 0.01, "mm": 0.001,
    "ft": 0.3048, "mi": 1609.344, "mile": 1609.344, "miles": 1609.344,
}
# IRI unit -> factor to m/km
_IRI_UNITS = {
    "m/km": 1.0, "mm/m": 1.0,
    "in/mi": 1.0 / IN_PER_MILE_PER_M_PER_KM, "in/mile": 1.0 / IN_PER_MILE_PER_M_PER_KM,
    "m/m": 1000.0,
}

# the SI unit of a channel -> the units a level on it may be written in (lower case) -> factor
G_N = 9.80665     # m/s^2, standard gravity
LEVEL_UNITS = {
    "m/s^2": {"m/s^2": 1.0, "m/s2": 1.0, "g": G_N},
    "rad/s^2": {"rad/s^2": 1.0, "rad/s2": 1.0},
    "m": _LENGTH_UNITS,
    "m/s": {"m/s": 1.0, "mm/s": 1e-3},
    "Pa": {"pa": 1.0, "kpa": 1e3, "mpa": 1e6, "bar": 1e5},
    "N": {"n": 1.0, "kn": 1e3},
    "A": {"a": 1.0, "ma": 1e-3},
}
_LEVEL_PATTERN = re.compile(r"^\s*" + _NUMBER + r"\s*([A-Za-z/^2 ]*?)\s*$")


class QuantityError(ToolkitError, ValueError):
    """A quantity written as text (speed, length, IRI, band, percentage) cannot be read."""


def _parse(text: object, units: dict[str, float], what: str, pattern: re.Pattern = _PATTERN) -> float:
    """A positive, finite SI value from ``text`` (a number and one of ``units``, lower case with
    spaces removed -> factor); ``pattern`` reads the number and the unit text."""
    if not isinstance(text, str):
        raise QuantityError(f"{what} must be text with a unit, got {text!r} "
                         f"(accepted units: {', '.join(units)})")
    m = pattern.match(text)
    if m is None:
        raise QuantityError(f"cannot read {what} {text!r}: expected a number followed by a unit "
                         f"(accepted units: {', '.join(units)})")
    value = float(m.group(1))
    unit = m.group(2).replace(" ", "").lower()
    if not unit:
        raise QuantityError(f"{what} {text!r} has no unit (accepted units: {', '.join(units)})")
    if unit not in units:
        raise QuantityError(f"{what} {text!r}: unknown unit {m.group(2).strip()!r} "
                         f"(accepted units: {', '.join(units)})")
    si = value * units[unit]
    if not math.isfinite(si) or si <= 0.0:
        raise QuantityError(f"{what} {text!r} must be positive and finite")
    return si


def parse_speed(text: str) -> float:
    """Speed from text such as ``"55mph"``, ``"88 km/h"`` or ``"24.6m/s"``.

    Parameters
    ----------
    text : str
        A positive number followed by one of ``m/s``, ``mps``, ``km/h``,
        ``kmh``, ``kph``, ``mph``, ``mi/h`` (case-insensitive, spaces allowed).

    Returns
    -------
    float
        Speed in m/s (1 mph = 0.44704 m/s exactly).

    Raises
    ------
    ValueError
        If the text has no unit, an unknown unit, or a non-positive value.

    Examples
    --------
    >>> round(parse_speed("55mph"), 4)
    24.5872
    >>> round(parse_speed("88km/h"), 4)
    24.4444
    """
    return _parse(text, _SPEED_UNITS, "speed")


def parse_length(text: str) -> float:
    """Length from text such as ``"500m"``, ``"0.5 km"`` or ``"100ft"``.

    Parameters
    ----------
    text : str
        A positive number followed by one of ``m``, ``km``, ``cm``, ``mm``,
        ``ft``, ``mi`` (case-insensitive).

    Returns
    -------
    float
        Length in m.

    Raises
    ------
    ValueError
        If the text has no unit, an unknown unit, or a non-positive value.

    Examples
    --------
    >>> parse_length("500m")
    500.0
    """
    return _parse(text, _LENGTH_UNITS, "length")


def parse_iri(text: str) -> float:
    """International Roughness Index from text such as ``"170in/mi"`` or ``"2.68m/km"``.

    Parameters
    ----------
    text : str
        A positive number followed by one of ``m/km``, ``mm/m``, ``in/mi``,
        ``in/mile``, ``m/m``.

    Returns
    -------
    float
        IRI in m/km (1 m/km = 63.36 in/mile).

    Raises
    ------
    ValueError
        If the text has no unit, an unknown unit, or a non-positive value.

    Examples
    --------
    >>> round(parse_iri("170in/mi"), 4)
    2.6831
    """
    return _parse(text, _IRI_UNITS, "IRI")


def parse_band(text: str) -> tuple[float, float]:
    """``"0.5-50Hz"`` / ``"0.5-50"`` -> (0.5, 50.0); raises QuantityError (a ValueError) with a clear message."""
    s = text.strip().lower().removesuffix("hz").strip()
    parts = s.split("-")
    if len(parts) != 2:
        raise QuantityError(f"band {text!r}: expected LOW-HIGH in Hz, e.g. 0.5-50Hz")
    try:
        lo, hi = float(parts[0]), float(parts[1])
    except ValueError:
        raise QuantityError(f"band {text!r}: expected LOW-HIGH in Hz, e.g. 0.5-50Hz") from None
    if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo < hi):
        raise QuantityError(f"band {text!r}: need 0 < low < high")
    return lo, hi


def parse_percent(text: str) -> float:
    """A positive percentage such as a tolerance: ``"2%"`` or ``"2"`` -> 2.0.

    Raises
    ------
    ValueError
        If the text (without a trailing ``%``) is not a number, or the number is not > 0
        (the caller words the message for its option, e.g. ``--tol '-1%': expected a
        percentage``).
    """
    t = text.strip().rstrip("%").strip()
    try:
        v = float(t)
    except ValueError:
        raise QuantityError(f"{text!r} is not a percentage") from None
    if not (v > 0) or not math.isfinite(v):
        raise QuantityError("must be > 0 and finite")
    return v


def parse_tolerance(text: str, option: str = "--tol") -> float:
    """A tolerance in percent, the ``%`` required: ``"2%"`` -> 2.0; 0 < tol < 100, finite.

    A bare number is refused (``"0.02"`` could mean 0.02 % or 2 %), with both readings in the
    message.  Raises :class:`QuantityError` naming ``option``.
    """
    if not isinstance(text, str):
        raise QuantityError(f"{option} {text!r}: expected a percentage with '%', e.g. 2%")
    t = text.strip()
    if not t.endswith("%"):
        try:
            v = float(t)
        except ValueError:
            raise QuantityError(f"{option} {text!r}: expected a percentage with '%', e.g. 2%") from None
        hint = f" or {v * 100:g}% if it is a fraction" if math.isfinite(v) and 0 < v < 1 else ""
        raise QuantityError(f"{option} {text!r}: the unit is required: write {t}%{hint}")
    try:
        v = float(t[:-1].strip())
    except ValueError:
        raise QuantityError(f"{option} {text!r}: expected a percentage with '%', e.g. 2%") from None
    if not math.isfinite(v) or not (0 < v < 100):
        raise QuantityError(f"{option} {text!r}: must be finite, above 0 % and below 100 % "
                            f"(an rms error of 100 % is no match at all)")
    return v


def check_road_iri(iri_m_per_km: float, what: str = "IRI") -> float:
    """Refuse an IRI that no road has: NaN, <= 0 or above :data:`MAX_ROAD_IRI_M_PER_KM`, naming the
    likely unit mistake.  Returns the value."""
    v = float(iri_m_per_km)
    if not math.isfinite(v):
        raise QuantityError(f"{what} is {v} (not a number): the profile has too few samples, "
                            f"gaps or non-finite heights")
    if v <= 0:
        raise QuantityError(f"{what} {v:g} m/km must be positive")
    if v > MAX_ROAD_IRI_M_PER_KM:
        hint = ""
        if v / 1000 <= MAX_ROAD_IRI_M_PER_KM:
            hint = f"; heights in mm read as m? (/1000: {v / 1000:.3g} m/km)"
        raise QuantityError(f"{what} {v:.4g} m/km ({v * IN_PER_MILE_PER_M_PER_KM:.4g} in/mile) is not "
                            f"a road's (at most {MAX_ROAD_IRI_M_PER_KM:g} m/km){hint}")
    return v


def parse_level(text: str, unit: str, what: str = "level") -> float:
    """A positive level in the SI ``unit`` of a channel from text such as ``"40m/s^2"``,
    ``"4g"``, ``"5mm"``, ``"20MPa"``, ``"100kN"`` or ``"8mA"`` (:data:`LEVEL_UNITS`).

    >>> parse_level("5mm", "m")
    0.005
    >>> round(parse_level("2g", "m/s^2"), 4)
    19.6133
    """
    units = LEVEL_UNITS.get(unit)
    if units is None:
        raise QuantityError(f"no units known for a {what} in {unit!r}")
    return _parse(text, units, what, _LEVEL_PATTERN)
