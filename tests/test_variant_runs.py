"""Variants the toolkit runs as it runs their base (plant.variants): on the base's default road."""

from __future__ import annotations

import pytest

from plant.parameters import load_bus
from plant.variants import draw_variant
from plant.vehicles import vehicle_path
from rpc.targets import road_target_defaults


@pytest.mark.parametrize("base", ["light_truck_leaf", "coach_soft", "bus_12m"])
def test_a_variant_keeps_its_base_s_default_road(base, tmp_path):
    """`rpc road --vehicle VARIANT` drives the base's default road (its [meta] road_iri and
    road_speed; the shipped bus gives none): before, a truck's variant was driven at 55 mph on
    170 in/mi instead of the truck's 40 mph on 250 in/mi."""
    path = tmp_path / "v.toml"
    path.write_text(draw_variant(base, 2).text, encoding="utf-8")
    want = road_target_defaults(load_bus(vehicle_path(base)))
    assert road_target_defaults(load_bus(path)) == want
    assert bool(want) == (base != "bus_12m")
