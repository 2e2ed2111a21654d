"""Linearisation: natural frequencies against hand formulas and DESIGN.md's sanity ranges."""

import numpy as np
import pytest

from innerloop import NLC, Rig
from plant import default_actuator, default_bus
from plant.linear import bus_modes, bus_state_space, hand_formulas, hydraulic_modes
from plant.parameters import pack_actuator, pack_bus

BUS = pack_bus(default_bus())
ACT = pack_actuator(default_actuator())


def test_bus_modes_match_hand_formulas():
    modes = {m.name: m for m in bus_modes(BUS)}
    assert sorted(modes) == sorted(["bounce", "pitch", "roll", "front_hop", "rear_hop",
                                    "front_tramp", "rear_tramp"])
    hand = hand_formulas(BUS)
    # the hand formulas treat each mode as uncoupled (bounce/pitch coupling through the
    # 40/60 load split, body/axle coupling through the suspension): 10 % covers that.
    for name, mode in modes.items():
        assert mode.freq_hz == pytest.approx(hand[name], rel=0.10), name
        assert 0.0 < mode.damping < 1.0, name


def test_bus_modes_in_sanity_ranges():
    modes = {m.name: m.freq_hz for m in bus_modes(BUS)}
    for name in ("bounce", "pitch", "roll"):
        assert 1.0 <= modes[name] <= 2.0, (name, modes[name])      # DESIGN.md: body about 1-2 Hz
    for name in ("front_hop", "rear_hop"):
        assert 8.0 <= modes[name] <= 15.0, (name, modes[name])     # wheel hop about 8-15 Hz


@pytest.mark.parametrize("lossless", [True, False], ids=["lossless", "shipped"])
def test_hydraulic_resonance(lossless):
    act = default_actuator()
    if lossless:     # the hand formula knows only the oil columns, the plate mass and the tyre
        act = act.replace(leakage_coefficient=0.0, coulomb_friction=0.0, viscous_friction=0.0)
    rig = Rig(NLC.paper_road(), actuator=act)
    eq = rig.equilibrium()
    packed = pack_actuator(act)
    modes = hydraulic_modes(BUS, packed, eq.y, eq.current)
    assert len(modes) == 4
    assert sorted(m.name for m in modes) == ["plate_FL", "plate_FR", "plate_RL", "plate_RR"]
    hand = hand_formulas(BUS, packed)
    for m in modes:
        key = "hydraulic_front" if m.name in ("plate_FL", "plate_FR") else "hydraulic_rear"
        if lossless:   # the wheel behind the tyre barely moves at 180 Hz: 2 %
            assert m.freq_hz == pytest.approx(hand[key], rel=0.02), m
            assert m.damping < 0.02
        else:          # cross-port leakage (Eq 3) and friction near rest damp and stiffen it
            assert m.freq_hz == pytest.approx(hand[key], rel=0.15), m
            assert 0.1 < m.damping < 0.7, m
        assert m.freq_hz > 3 * 50.0          # well above the 0.5-50 Hz road band


def test_front_input_reaches_rear_only_through_body():
    """Structural zeros of the linear bus: a front contact input and the front axle states act on
    the rear axle only through the body (sprung-mass) coordinates."""
    sys = bus_state_space(BUS)
    A, B = np.asarray(sys.A), np.asarray(sys.B)
    rear_rows = [12, 13]          # accelerations of z_ur, phi_ur
    front_cols = [3, 4, 10, 11]   # z_uf, phi_uf and their rates
    assert np.all(A[np.ix_(rear_rows, front_cols)] == 0.0)
    assert np.all(B[np.ix_(rear_rows, [0, 1])] == 0.0)
    body_cols = [0, 1, 2, 7, 8, 9]
    assert np.any(A[np.ix_(rear_rows, body_cols)] != 0.0)    # ... and the body does couple
