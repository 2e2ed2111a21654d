"""Road profiles: ISO 8608 generation, IRI (ASTM E1926), wheel inputs.

This package is the public face of the road code; the implementation sits in
private modules (``plant.road._gen``, ``_iri``, ``_profile``, ``_wheel``); the
text parsers live in :mod:`plant.units` and are re-exported here.  Reading and
writing profile files (column text, ERD) is a file format and lives beside the
others: :func:`rpc.io.read_profile`, :func:`rpc.io.write_profile`.  Methods,
formulas and choices are written down in ``docs/roads.md``.

Units: distance and elevation in m, spatial frequency in cycles/m, PSD in m^3,
IRI in m/km (1 m/km = 63.36 in/mile), speed in m/s, sample rate in Hz.
Signals follow the project convention (``docs/conventions.md``): time last,
``(n_channels, n_samples)``, corner order FL, FR, RR, RL.

Typical use::

    from plant.road import paper_road, wheel_inputs, parse_speed
    road = paper_road()                                   # 500 m, 170 in/mile
    drive = wheel_inputs(road, parse_speed("55mph"), 5.9, fs=1024)
"""

from __future__ import annotations

from ..units import IN_PER_MILE_PER_M_PER_KM, parse_iri, parse_length, parse_speed

from ._gen import (
    ISO8608_CLASSES,
    ISO8608_N0,
    PAPER_ROAD_SEED,
    generate_profile,
    iso8608_class,
    iso8608_psd,
    paper_road,
    scale_to_iri,
    track_coherence,
)
from ._iri import GOLDEN_CAR, IRI_SPEED_MPS, IRIResult, golden_car_gain, iri
from ._profile import RoadError, RoadProfile
from ._wheel import WHEEL_CHANNELS, wheel_input_velocities, wheel_inputs

__all__ = [
    # containers and errors
    "RoadProfile",
    "IRIResult",
    "RoadError",
    # ISO 8608 generation
    "ISO8608_CLASSES",
    "ISO8608_N0",
    "iso8608_psd",
    "iso8608_class",
    "track_coherence",
    "generate_profile",
    "scale_to_iri",
    "paper_road",
    "PAPER_ROAD_SEED",
    # IRI
    "iri",
    "golden_car_gain",
    "GOLDEN_CAR",
    "IRI_SPEED_MPS",
    "IN_PER_MILE_PER_M_PER_KM",
    # wheel inputs
    "wheel_inputs",
    "wheel_input_velocities",
    "WHEEL_CHANNELS",
    # text parsing (defined in plant.units)
    "parse_speed",
    "parse_length",
    "parse_iri",
]
