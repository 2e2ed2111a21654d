"""Issue 12: physical limits decide what is played.  Before play: the stroke and the plate
velocity the valve can deliver at the static load; the command velocity/acceleration rules are an
option (off by default).  After play: valve current, actuator force; the simulator's own stops
(end stop, cavitation, over-pressure) name quantity, corner and time."""

from __future__ import annotations

import numpy as np
import pytest

from innerloop import NLC, Rig
from innerloop.rig import deliverable_velocity, rated_force
from plant import _physics as ph
from plant.channels import SPINDLE_CHANNELS
from plant.parameters import default_actuator
from plant.signals import TimeHistory
from rpc.iteration import IterationSettings, iterate

from test_iterate import FS, STAND_IN, LinearRig


def _sine_target(rig: LinearRig, corner: int, amp: float, freq: float = 12.0, seconds: float = 4.0):
    t = np.arange(int(seconds * FS)) / FS
    u = np.zeros((4, t.size))
    u[corner] = amp * np.sin(2 * np.pi * freq * t)
    return TimeHistory(rig.response(u), FS, SPINDLE_CHANNELS, ("m/s^2",) * 4)


def test_deliverable_velocity_formula_and_the_shipped_figures():
    act = default_actuator()
    # Q(i_rated, dp) = Q_rated sqrt(dp / dp_rated), dp = p_s - p_r - |p_L|, v = Q / A
    v = deliverable_velocity(act, [0.0, 8e6, -8e6, act.supply_pressure])
    q0 = act.rated_flow * np.sqrt((act.supply_pressure - act.return_pressure) / act.rated_pressure_drop)
    assert v[0] == pytest.approx(q0 / act.area_bottom)
    assert v[1] == pytest.approx(v[2]) and v[3] == 0.0
    vmax = Rig(NLC.paper_road()).deliverable_velocity()          # 12 m bus, static loads
    # the static load from statics alone: the body's weight split by its lever arms (the front
    # axle carries m_s g l_r / (l_f + l_r)), plus the axle's and the plate's weight, half per
    # side; equal piston areas: p_L = F / A.  The shipped figures: 1.492 m/s front (p_L = 5.29
    # MPa), 1.356 m/s rear (7.98 MPa)
    from plant.parameters import GRAVITY, default_bus
    bus = default_bus()
    assert act.area_bottom == act.area_top
    axle = np.array([bus.sprung_mass * bus.lr / (bus.lf + bus.lr) + bus.front_mass,
                     bus.sprung_mass * bus.lf / (bus.lf + bus.lr) + bus.rear_mass]) * GRAVITY / 2
    p_load = (np.repeat(axle, 2) + act.moving_mass * GRAVITY) / act.area_bottom
    v_statics = act.rated_flow * np.sqrt((act.supply_pressure - act.return_pressure - p_load)
                                         / act.rated_pressure_drop) / act.area_bottom
    assert vmax == pytest.approx(v_statics, rel=1e-9)
    assert vmax[1] == pytest.approx(vmax[0], rel=1e-12) and vmax[3] == pytest.approx(vmax[2], rel=1e-12)
    assert vmax[2] < vmax[0]                                     # the rear axle carries more
    assert rated_force(act) == pytest.approx(21e6 * 5.655e-3)


def test_drive_beyond_the_deliverable_velocity_is_refused_before_play():
    rig = LinearRig()
    res = iterate(_sine_target(rig, 2, 0.022), frf=rig.frf(), simulate=rig, max_iter=2, **STAND_IN)
    assert rig.calls == 0 and not res.limits_ok and res.iterations == 0
    assert "iteration 1: drive not played" in res.message
    assert "plate velocity RR 1.7" in res.message and "> 1.356 m/s" in res.message
    assert "command" not in res.message                    # not the command rule: it is off


def test_drive_breaking_only_the_old_command_rule_is_played_and_refused_with_the_option_on():
    # a rig whose valve delivers 1.5 x the shipped flow: the 1.7 m/s drive is within it
    big = Rig(NLC.paper_road(), actuator=default_actuator().replace(rated_flow=1.5 * 5.667e-3))
    assert min(big.deliverable_velocity()) > 2.0
    rig = LinearRig()
    target = _sine_target(rig, 2, 0.022)
    res = iterate(target, frf=rig.frf(), simulate=rig, controller=big, max_iter=2)
    assert rig.calls >= 1 and res.limits_ok and res.converged, res.message
    assert max(res.records[0].limits["peak_velocity_mps"]) > 1.5     # over the old 1.5 m/s rule
    rig = LinearRig()
    on = iterate(target, frf=rig.frf(), simulate=rig, controller=big, max_iter=2,
                 limits={"command_limits": True})
    assert rig.calls == 0 and not on.limits_ok
    assert "command velocity RR 1.7" in on.message and "> 1.5 mps (command_limits on)" in on.message
    # the old keys keep working: an explicit command velocity switches the rule on
    s = IterationSettings(limits={"velocity_mps": 0.8})
    assert s.limits["command_limits"] == 1.0 and s.limits["velocity_mps"] == 0.8
    assert IterationSettings().limits["command_limits"] == 0.0


class _Forceful(LinearRig):
    """The stand-in reporting a force of 125 kN at RR at t = 1.25 s, and the valve current."""

    def __call__(self, drive):
        out = super().__call__(drive)
        return out.with_meta(max_force_n=[50e3, 50e3, 125e3, 60e3], max_force_time_s=[0.1, 0.2, 1.25, 0.3],
                             max_current_a=[1e-3] * 4, max_current_time_s=[0.0] * 4)


def test_force_beyond_the_rated_force_stops_naming_quantity_corner_and_time():
    rig = _Forceful()
    res = iterate(_sine_target(rig, 0, 1e-3), frf=rig.frf(), simulate=rig, max_iter=3, **STAND_IN)
    assert rig.calls == 1 and not res.limits_ok and not res.converged
    assert "iteration 1: actuator force 125.0 kN at RR at t = 1.2500 s beyond the rated" in res.message
    assert "118.8 kN" in res.message
    assert res.records[0].max_force_n == [50e3, 50e3, 125e3, 60e3]


def test_saturated_current_names_corner_and_time():
    class Saturating(LinearRig):
        def __call__(self, drive):
            return super().__call__(drive).with_meta(max_current_a=[1e-3, 9.5e-3, 1e-3, 1e-3],
                                                     max_current_time_s=[0, 0.75, 0, 0])
    rig = Saturating()
    res = iterate(_sine_target(rig, 0, 1e-3), frf=rig.frf(), simulate=rig, max_iter=3, **STAND_IN)
    assert not res.limits_ok and "valve current 9.50 mA at FR at t = 0.7500 s" in res.message


@pytest.mark.parametrize("status, code, value, words", [
    (ph.STATUS_CAVITATION, 12, -0.12e6, ("cavitation", "top chamber", "actuator RR", "t = 0.5000 s")),
    (ph.STATUS_OVERPRESSURE, 3, 22.5e6, ("pressure beyond the supply limit", "bottom chamber",
                                         "actuator RL", "t = 0.5000 s")),
    (ph.STATUS_END_STOP, 1, 0.126, ("end stop", "actuator FR", "t = 0.5000 s")),
])
def test_simulator_stops_name_quantity_corner_and_time(status, code, value, words):
    rig = Rig(NLC.paper_road())
    err = rig._limit_error(status, np.array([code, value, 2500.0]), None)
    assert all(w in str(err) for w in words), str(err)
    assert err.corner == words[-2].split()[-1] and err.time == pytest.approx(0.5)

    def stops(drive):
        raise err
    stand_in = LinearRig()
    res = iterate(_sine_target(stand_in, 0, 1e-3), frf=stand_in.frf(), simulate=stops, **STAND_IN)
    assert not res.limits_ok and all(w in res.message for w in words)


def test_pid_plate_velocity_is_the_drive_through_the_loop():
    """PID + dp: the plate lags its command above the loop's crossover (8 Hz rear), so a 20 Hz
    command of 1.7 m/s at RR asks the valve for far less plate velocity: it is played."""
    from innerloop import PID

    pid = Rig(PID.paper_road())
    H = np.abs(pid.plate_transfer(np.array([1.0, 20.0])))
    assert H[2, 0] == pytest.approx(1.0, abs=0.05) and H[2, 1] < 0.45
    assert Rig(NLC.paper_road()).plate_transfer(np.array([1.0])) is None
    rig = LinearRig()
    target = _sine_target(rig, 2, 0.0135, freq=20.0)
    res = iterate(target, frf=rig.frf(), simulate=rig, controller=pid, max_iter=1)
    assert rig.calls == 1 and res.limits_ok, res.message
    lim = res.records[0].limits
    assert lim["peak_velocity_mps"][2] > 1.6 and lim["peak_plate_velocity_mps"][2] < 0.8
    rig = LinearRig()
    nlc = iterate(target, frf=rig.frf(), simulate=rig, controller=Rig(NLC.paper_road()), max_iter=1)
    assert rig.calls == 0 and "plate velocity RR 1.7" in nlc.message
