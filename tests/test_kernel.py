"""The compiled kernel against the solve_ivp reference, convergence in the time step, and runs
that leave the physical envelope."""

import numpy as np
import pytest

from innerloop import NLC, PID, OpenLoop, Rig, RigLimitError, reference_from_drive, step_reference
from innerloop.reference import simulate_reference
from plant import default_bus
from plant.road import paper_road, parse_speed, wheel_inputs


@pytest.fixture(scope="module")
def road_drive():
    """The first 3 s of the default road at 55 mph, as load-plate commands (m)."""
    wi = wheel_inputs(paper_road(), parse_speed("55mph"), default_bus().wheelbase, fs=1024.0)
    return wi.data[:, : 3 * 1024], wi.fs


@pytest.mark.parametrize("controller", [NLC.paper_road(), PID.paper_road()], ids=["nlc", "pid"])
def test_kernel_agrees_with_reference(controller):
    rig = Rig(controller)
    ref = step_reference(int(0.12 * rig.fs), rig.fs, 3, t0=0.06, T=0.02, amplitude=0.02)
    fast = rig.simulate(reference=ref).outputs
    slow = simulate_reference(rig, ref).outputs
    # the kernel's third-order fixed step (0.2 ms) against DOP853 at rtol 1e-10: plate positions
    # to 0.05 um (the step moves 20 mm), other channels to 1e-3 of their range
    assert np.abs(fast.data[:4] - slow.data[:4]).max() < 5e-8
    # other channels: to 1e-3 of the range of that quantity over the four corners
    rng = np.ptp(slow.data, axis=1)
    group = np.array([rng[(k // 4) * 4:(k // 4) * 4 + 4].max() if k < 36 else rng[k]
                      for k in range(rng.size)]) + 1e-12
    rel = np.abs(fast.data - slow.data).max(axis=1) / group
    assert rel.max() < 1e-3, fast.names[int(np.argmax(rel))]


@pytest.mark.parametrize("controller", [NLC.paper_road(), PID.paper_road()], ids=["nlc", "pid"])
def test_halving_the_step_is_negligible(controller, road_drive):
    data, fs = road_drive
    ref = reference_from_drive(data, fs, 5000.0)
    a = Rig(controller, substeps=1).simulate(reference=ref)
    b = Rig(controller, substeps=2).simulate(reference=ref)
    amp = np.abs(b.outputs.data[:4]).max()
    diff = np.abs(a.outputs.data[:4] - b.outputs.data[:4]).max()
    # measured: < 2 um for PID, < 0.3 um for NLC, on plates moving +/-10 mm (docs/model.md)
    assert diff < 2e-4 * amp
    e_a, e_b = a.tracking_error(), b.tracking_error()
    assert np.allclose(e_a, e_b, rtol=0.02)


def test_end_stop_stops_the_run_with_a_clear_message():
    rig = Rig(NLC.paper_road())
    ref = step_reference(int(2.0 * rig.fs), rig.fs, 1, amplitude=0.3, t0=1.0, T=0.3)  # slow, too far
    with pytest.raises(RigLimitError, match=r"end stop on actuator FR \(x_p = 125\.\d mm") as info:
        rig.simulate(reference=ref)
    err = info.value
    assert err.corner == "FR" and 0.5 < err.time < 2.0
    assert err.partial is not None and err.partial.outputs.n_samples == int(round(err.time * rig.fs))


def test_full_valve_current_stops_at_a_pressure_limit():
    rig = Rig(OpenLoop())
    n = int(0.5 * rig.fs)
    ref = np.zeros((4, 4, n))
    ref[2, 0, :] = 9e-3              # RR valve wide open, no position control
    with pytest.raises(RigLimitError, match=r"rig run stopped at t = \d\.\d{4} s: .*actuator RR") as info:
        rig.simulate(reference=ref)
    assert info.value.kind in ("end stop", "cavitation", "pressure beyond the supply limit")


def test_nan_drive_is_refused():
    rig = Rig(NLC.paper_road())
    drive = np.zeros((4, 100))
    drive[1, 50] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        rig.simulate(drive, fs=1000.0)


def test_spool_dynamics_are_a_model_mismatch_for_the_nlc():
    """With the servovalve's spool dynamics on (120 Hz), the NLC, designed for a static valve,
    still tracks the rear step but less well; the valve current state lags the command."""
    from plant import default_actuator

    ref = step_reference(5000, 5000.0, 3)
    ideal = Rig(NLC.paper_tuning()).simulate(reference=ref)
    slow = Rig(NLC.paper_tuning(), actuator=default_actuator().replace(spool_dynamics=True))
    lagged = slow.simulate(reference=ref)
    e_ideal = np.abs(ideal.reference.data[3] - ideal.outputs["plate_RL_pos"]).max()
    e_lag = np.abs(lagged.reference.data[3] - lagged.outputs["plate_RL_pos"]).max()
    assert e_lag > 2 * e_ideal
    assert e_lag < 5e-3                                   # still tracks (stable)
    spool = lagged.final_state[14 + 6 * 3 + 4]
    assert np.isfinite(spool)


@pytest.mark.slow
@pytest.mark.parametrize("controller", [NLC.paper_road(), PID.paper_road()], ids=["nlc", "pid"])
def test_kernel_agrees_with_reference_on_a_random_four_corner_drive(controller):
    """Two seconds of uncorrelated random drives on all four plates at once (0.5-20 Hz, 3 mm rms,
    tapered in and out), so that the four loops, the bus's coupling, both valve-current signs and
    the dampers' rebound and bump all take part; the kernel against DOP853 at rtol 1e-10."""
    rig = Rig(controller)
    fs, n = 1024.0, 2048
    rng = np.random.default_rng(12)
    X = np.fft.rfft(rng.normal(size=(4, n)), axis=1)
    f = np.fft.rfftfreq(n, 1 / fs)
    X[:, (f < 0.5) | (f > 20.0)] = 0
    drive = np.fft.irfft(X, n=n, axis=1)
    drive *= 3e-3 / drive.std(axis=1, keepdims=True)
    drive *= np.sin(np.pi * np.minimum(1.0, np.minimum(np.arange(n), n - 1 - np.arange(n)) / 256)) ** 2
    ref = reference_from_drive(drive, fs, rig.fs)
    fast = rig.simulate(reference=ref).outputs
    slow = simulate_reference(rig, ref).outputs
    names = list(fast.names)
    cur = np.array([fast[f"valve_{c}_current"] for c in ("FL", "FR", "RR", "RL")])
    assert (cur > 0).any() and (cur < 0).any()                     # both valve edges worked
    # the same tolerances as the short step above: plates to 0.05 um (here they move ~10 mm),
    # every other channel to 1e-3 of the range of its quantity over the four corners
    assert np.abs(fast.data[:4] - slow.data[:4]).max() < 5e-8
    rng_ = np.ptp(slow.data, axis=1)
    group = np.array([rng_[(k // 4) * 4:(k // 4) * 4 + 4].max() if k < 36 else rng_[k]
                      for k in range(rng_.size)]) + 1e-12
    rel = np.abs(fast.data - slow.data).max(axis=1) / group
    assert rel.max() < 1e-3, names[int(np.argmax(rel))]
