"""The realistic rig's NLC: pole placement from the sampled closed loop (innerloop.nlc_design), the
valve's null leakage (underlapped spool), and the realistic rig's inner-loop tuning."""

from __future__ import annotations

import math

import numpy as np
import pytest

import plant._physics as ph
from innerloop import NLC, PID, Rig, RigLimitError, make_rig, rig_controller
from innerloop.nlc_design import design_cases, design_nlc_poles, loop_modes
from innerloop.rig import realistic_rig
from plant.imperfections import KDP_READINGS, default_imperfections
from plant.parameters import ParameterError, default_actuator, default_rig_settings, pack_actuator
from rpc.targets import default_target, read_target

IMP = default_imperfections()


@pytest.fixture(scope="module")
def wheel_inputs():
    w = read_target(default_target()).wheel_inputs
    return w.data[:, : int(6 * w.fs)], w.fs      # the first 6 s of the default road


def test_shipped_poles_are_the_design_result():
    d = design_nlc_poles()
    assert np.allclose(d.poles, IMP.nlc_poles, rtol=1e-9)
    assert d.min_damping == IMP.nlc_min_damping
    assert min(z for z, _ in d.cases.values()) >= IMP.nlc_min_damping
    # the next faster step fails the rule in at least one case
    base = np.asarray(default_rig_settings().nlc_poles)
    faster = (d.scale + IMP.nlc_scale_step) * base
    worst = min(loop_modes(realistic_rig(NLC(tuple(faster)), imperfections=c)).least_damped(
        IMP.nlc_min_frequency)[0] for c in design_cases(IMP).values())
    assert worst < IMP.nlc_min_damping


def test_paper_poles_fail_the_rule_and_the_road(wheel_inputs):
    data, fs = wheel_inputs
    paper = NLC.paper_road()
    z, f = loop_modes(realistic_rig(paper)).least_damped(IMP.nlc_min_frequency)
    assert z < IMP.nlc_min_damping and 100 < f < 250       # the hydraulic/valve mode
    with pytest.raises(RigLimitError):
        realistic_rig(paper).simulate(data, fs=fs)


def test_designed_nlc_runs_the_road_in_the_papers_order_of_magnitude(wheel_inputs):
    data, fs = wheel_inputs
    real = make_rig("nlc", "realistic").simulate(data, fs=fs).tracking_error()
    ideal = make_rig("nlc", "ideal").simulate(data, fs=fs).tracking_error()
    assert np.all(real > 10 * ideal)                        # the ideal NLC's microns are gone
    assert np.all((real > 0.02e-3) & (real < 1.0e-3))        # paper: 0.06-0.21 mm


def test_rig_controller_tuning():
    nlc = rig_controller("nlc", "realistic")
    assert isinstance(nlc, NLC) and nlc.poles == IMP.nlc_poles
    assert rig_controller("nlc", "ideal") == NLC.paper_road()
    pid = rig_controller("pid", "realistic", IMP.replace(pid_kdp_unit="mA/psi"))
    assert np.allclose(pid.kdp, np.asarray(PID.paper_road().kdp) * KDP_READINGS["mA/psi"])
    assert pid.kp == PID.paper_road().kp
    with pytest.raises(ParameterError):
        rig_controller("nlc", "wet")
    # the realistic rig's NLC believes the [nlc_model] actuator, not the plant's
    rig = make_rig("nlc", "realistic")
    assert rig.nlc_model is not None
    assert math.isclose(rig.nlc_model.bulk_modulus, default_actuator().bulk_modulus * 1.1)
    assert rig.actuator.valve_underlap > 0 and rig.nlc_model.valve_underlap == 0.0


def test_underlapped_valve_flows():
    act = default_actuator()
    u0 = IMP.valve_underlap(act)
    pk = pack_actuator(act.replace(valve_underlap=u0))
    crit = pack_actuator(act)
    pm = 0.5 * (act.supply_pressure + act.return_pressure)
    # at null, unloaded: the four edges pass the datasheet's null leakage from supply to return
    qb_in = pk.cv * u0 * math.sqrt(act.supply_pressure - pm)
    assert math.isclose(2 * qb_in, IMP.null_leakage_flow, rel_tol=1e-12)
    qb, qt = ph.underlapped_flows(pm, pm, 0.0, pk)
    assert abs(qb) < 1e-15 and abs(qt) < 1e-15           # balanced: no net flow into a chamber
    # loaded at null: the bottom chamber (higher pressure) drains, the top one fills: a restoring flow
    qb, qt = ph.underlapped_flows(13e6, 8e6, 0.0, pk)
    assert qb < 0 and qt < 0
    # beyond the underlap the valve is the critically centred one with its opening shifted by u0
    for i in (0.5e-3, -0.7e-3):
        qb, qt = ph.underlapped_flows(13e6, 8e6, i, pk)
        phib, phit = ph.valve_port_functions(13e6, 8e6, i, crit)
        shift = u0 if i > 0 else -u0
        assert math.isclose(qb, crit.cv * (i + shift) * phib, rel_tol=1e-12)
        assert math.isclose(qt, crit.cv * (i + shift) * phit, rel_tol=1e-12)
    # u0 = 0 leaves the ideal rig's flows untouched
    assert pack_actuator(act).u0 == 0.0


def test_loop_modes_see_the_instability_the_simulator_shows(wheel_inputs):
    data, fs = wheel_inputs
    imp = IMP.replace(leakage=True, pid_kdp_unit="mA/psi")
    rig = realistic_rig(rig_controller("pid", "realistic", imp), imperfections=imp)
    z, _ = loop_modes(rig).least_damped(IMP.nlc_min_frequency)
    assert z < 0
    with pytest.raises(RigLimitError):
        realistic_rig(rig_controller("pid", "realistic", imp), imperfections=imp).simulate(data, fs=fs)


def test_design_refuses_when_nothing_passes():
    with pytest.raises(ParameterError, match="no NLC pole scale"):
        design_nlc_poles(IMP.replace(nlc_min_damping=0.99, nlc_scale_step=0.5))
