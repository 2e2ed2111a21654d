"""Text parsing of quantities with units (plant.units): speed, length, IRI, band, percentage."""

from __future__ import annotations

import pytest

import plant.road
import rpc.identify
from plant.units import (
    IN_PER_MILE_PER_M_PER_KM,
    parse_band,
    parse_iri,
    parse_length,
    parse_percent,
    parse_speed,
)


@pytest.mark.parametrize("text, expected", [
    ("55mph", 55 * 0.44704), ("35 mph", 35 * 0.44704), ("88km/h", 88 / 3.6),
    ("88 KPH", 88 / 3.6), ("24.6m/s", 24.6), ("1e1 m/s", 10.0), (" 30 kmh ", 30 / 3.6),
])
def test_parse_speed(text, expected):
    assert parse_speed(text) == pytest.approx(expected, rel=1e-12)


@pytest.mark.parametrize("text, expected", [
    ("500m", 500.0), ("0.5 km", 500.0), ("100ft", 30.48), ("250 mm", 0.25), ("1mi", 1609.344),
])
def test_parse_length(text, expected):
    assert parse_length(text) == pytest.approx(expected, rel=1e-12)


@pytest.mark.parametrize("text, expected", [
    ("170in/mi", 170 / 63.36), ("170 in/mile", 170 / 63.36), ("2.68m/km", 2.68),
    ("2.68 mm/m", 2.68), ("0.00268 m/m", 2.68),
])
def test_parse_iri(text, expected):
    assert parse_iri(text) == pytest.approx(expected, rel=1e-12)


@pytest.mark.parametrize("func, text, match", [
    (parse_speed, "55", r"speed '55' has no unit \(accepted units: m/s"),
    (parse_speed, "55 knots", r"speed '55 knots': unknown unit 'knots'"),
    (parse_speed, "fast", r"cannot read speed 'fast'"),
    (parse_speed, "-5m/s", r"speed '-5m/s' must be positive"),
    (parse_speed, 24.6, r"speed must be text with a unit, got 24\.6"),
    (parse_length, "500", r"length '500' has no unit"),
    (parse_length, "0m", r"length '0m' must be positive"),
    (parse_length, "5 parsecs", r"unknown unit 'parsecs'"),
    (parse_iri, "170", r"IRI '170' has no unit \(accepted units: m/km"),
    (parse_iri, "170 in/ft", r"IRI '170 in/ft': unknown unit 'in/ft'"),
])
def test_parse_errors(func, text, match):
    with pytest.raises(ValueError, match=match):
        func(text)


def test_one_parser_re_exported():
    """plant.road and rpc.identify hand out the plant.units functions themselves, not copies."""
    assert plant.road.parse_speed is parse_speed
    assert plant.road.parse_length is parse_length
    assert plant.road.parse_iri is parse_iri
    assert plant.road.IN_PER_MILE_PER_M_PER_KM == IN_PER_MILE_PER_M_PER_KM == 63.36
    assert rpc.identify.parse_band is parse_band


@pytest.mark.parametrize("text, expected", [("2%", 2.0), ("2", 2.0), (" 0.5 % ", 0.5), ("1e-1%", 0.1)])
def test_parse_percent(text, expected):
    assert parse_percent(text) == expected


@pytest.mark.parametrize("text", ["0%", "-1%", "nan", "two%", "%", ""])
def test_parse_percent_refuses(text):
    with pytest.raises(ValueError):
        parse_percent(text)
