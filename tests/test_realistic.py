"""The realistic rig (issue 12): each imperfection acts when switched on and not when off, the
ideal rig is unchanged, everything random is reproducible with its seed."""

import numpy as np
import pytest

from innerloop import NLC, PID, OpenLoop, Rig, make_rig, realistic_rig, step_reference
from innerloop._kernel import run_rig
from plant.channels import RIG_CHANNELS, RIG_UNITS
from plant.imperfections import (actuator_at_temperature, daq_chain, default_imperfections,
                                 feedback_noise, load_imperfections, oil_viscosity, quantise)
from plant.parameters import ParameterError, default_actuator, pack_actuator

IMP = default_imperfections()
NONE = IMP.none()


def _step(rig, n=600, amplitude=0.005):
    return step_reference(n, rig.fs, None, amplitude=amplitude, t0=0.04, T=0.01)


# -- the file ----------------------------------------------------------------------------------
def test_file_values_and_switches():
    assert IMP.spool and IMP.delay and IMP.sensors and IMP.daq and IMP.oil and not IMP.leakage
    assert IMP.delay_samples >= 1
    assert IMP.lvdt_step == pytest.approx(0.25 / 65536)
    assert IMP.pressure_step == pytest.approx(35e6 / 65536)
    assert not NONE.any and IMP.any
    with pytest.raises(ParameterError):
        IMP.replace(no_such_field=1)


def test_unknown_and_missing_keys_refused(tmp_path):
    text = (default_imperfections().source_file and open(default_imperfections().source_file).read())
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace("[delay]\n", "[delay]\njitter = { value = 1, unit = \"\", source = \"x\" }\n"))
    with pytest.raises(ParameterError, match="unknown key"):
        load_imperfections(bad)
    lines = [ln for ln in text.splitlines() if not ln.startswith("warmup_rate")]
    bad.write_text("\n".join(lines))
    with pytest.raises(ParameterError, match="missing key"):
        load_imperfections(bad)
    bad.write_text(text.replace('lvdt_noise_rms = { value = 5.0e-6, unit = "m"',
                                'lvdt_noise_rms = { value = 5.0e-6, unit = "mm"'))
    with pytest.raises(ParameterError, match="unit"):
        load_imperfections(bad)


# -- the ideal rig -----------------------------------------------------------------------------
def test_everything_off_is_the_ideal_rig():
    rig = Rig(PID.paper_road(), imperfections=NONE)
    assert rig.imperfections is None and rig.rig_name == "ideal" and rig.oil_temperature is None
    assert make_rig(PID.paper_road(), "ideal").rig_name == "ideal"
    assert make_rig(PID.paper_road(), "realistic").rig_name == "realistic"
    with pytest.raises(ParameterError):
        make_rig(PID.paper_road(), "lab")


@pytest.mark.parametrize("controller", [NLC.paper_road(), PID.paper_road()], ids=["nlc", "pid"])
def test_realistic_kernel_with_nothing_on_is_bit_identical(controller):
    """The realistic kernel path (noise, steps, delay line, model all passed) with zero noise, no
    quantisation and no delay gives the ideal kernel's samples bit for bit."""
    rig = Rig(controller)
    ref_t = np.ascontiguousarray(_step(rig).transpose(2, 0, 1))
    ideal = rig.simulate(reference=_step(rig)).outputs.data
    eq = rig.equilibrium()
    y = eq.y.copy()
    cs = rig._initial_controller_state(eq)
    n = ref_t.shape[0]
    out = np.empty((n, len(RIG_CHANNELS)))
    status = run_rig(y, ref_t, controller.kind, np.ascontiguousarray(controller.gains()), cs, rig._bus,
                     rig._act, 1.0 / rig.fs, rig.substeps, np.ascontiguousarray(eq.deflection), out,
                     np.zeros(3), np.zeros(4), rig._act, np.zeros((n, 4, 3)), np.zeros(3),
                     np.zeros((0, 4)))
    assert status == 0
    assert np.array_equal(out.T, ideal)


# -- control delay -----------------------------------------------------------------------------
@pytest.mark.parametrize("n_delay", [1, 3])
def test_delay_shifts_open_loop_response_by_n_samples(n_delay):
    base = NONE.replace(delay=True, delay_samples=1, sensors=True, noise_scale=0.0,
                        lvdt_bits=32, pressure_bits=32)
    # sensors on at zero noise and 32-bit steps: the open loop reads no feedback anyway
    r0 = Rig(OpenLoop(), imperfections=base.replace(delay=False))
    r1 = Rig(OpenLoop(), imperfections=base.replace(delay_samples=n_delay))
    i0 = r0.equilibrium().current
    n = 400
    ref = np.zeros((4, 4, n))
    ref[:, 0, :] = i0[:, None]
    ref[:, 0, 100:] += 0.5e-3
    a = r0.simulate(reference=ref).outputs
    b = r1.simulate(reference=ref).outputs
    for name in ("valve_FL_current", "plate_RR_pos", "chamber_FR_pb"):
        x, z = a[name], b[name]
        assert np.allclose(z[n_delay:], x[:-n_delay], rtol=1e-9, atol=1e-12 * np.abs(x).max()), name
        assert not np.allclose(z, x, rtol=1e-9, atol=1e-12 * np.abs(x).max())
    assert np.all(b["valve_FL_current"][100:100 + n_delay] == i0[0])


# -- feedback transducers ----------------------------------------------------------------------
def test_feedback_noise_rms_and_seed():
    rng = np.random.default_rng(1)
    noise = feedback_noise(IMP, 200_000, rng)
    assert noise.shape == (200_000, 4, 3)
    assert np.std(noise[:, :, 0]) == pytest.approx(IMP.lvdt_noise_rms, rel=0.01)
    assert np.std(noise[:, :, 1:]) == pytest.approx(IMP.pressure_noise_rms, rel=0.01)
    assert np.array_equal(noise, feedback_noise(IMP, 200_000, np.random.default_rng(1)))
    assert np.std(feedback_noise(IMP.replace(noise_scale=2.0), 1000, np.random.default_rng(1))[:, :, 0]) \
        == pytest.approx(2 * np.std(noise[:1000, :, 0]), rel=1e-12)


def test_quantise_rounds_to_the_step():
    step = IMP.lvdt_step
    x = np.array([0.0, 0.4 * step, 0.6 * step, -1.49 * step, 1e-3])
    q = quantise(x, step)
    assert np.allclose(q / step, np.round(q / step), atol=1e-9)
    assert np.all(np.abs(q - x) <= 0.5 * step + 1e-18)
    assert np.allclose(q[:4], [0.0, 0.0, step, -step])
    assert quantise(x, 0.0) is x


def test_sensor_noise_acts_on_the_loop_reproducibly():
    imp = NONE.replace(sensors=True, noise_scale=20.0)
    ref = None
    runs = {}
    for key, seed in (("a", 1), ("b", 1), ("c", 2)):
        rig = Rig(PID.paper_road(), imperfections=imp, seed=seed)
        ref = _step(rig) if ref is None else ref
        runs[key] = rig.simulate(reference=ref).outputs
    clean = Rig(PID.paper_road()).simulate(reference=ref).outputs
    assert np.array_equal(runs["a"].data, runs["b"].data)
    assert not np.array_equal(runs["a"].data, runs["c"].data)
    # the plate moves with the noisy feedback, but the recorded plate position is the true one
    d = runs["a"]["valve_FL_current"] - clean["valve_FL_current"]
    assert np.std(d) > 1e-7
    assert runs["a"].meta["seed"] == 1 and runs["a"].meta["rig"] == "realistic"


def test_successive_runs_draw_new_noise_and_reset_restarts():
    rig = Rig(PID.paper_road(), imperfections=NONE.replace(sensors=True))
    ref = _step(rig, n=200)
    a = rig.simulate(reference=ref).outputs.data
    b = rig.simulate(reference=ref).outputs.data
    rig.reset_oil()
    c = rig.simulate(reference=ref).outputs.data
    assert not np.array_equal(a, b) and np.array_equal(a, c)


# -- measured-response chain -------------------------------------------------------------------
def test_daq_antialias_and_noise():
    fs = 5000.0
    t = np.arange(20000) / fs
    quiet = IMP.replace(noise_scale=0.0)
    x = np.vstack([10 * np.sin(2 * np.pi * 20 * t), 10 * np.sin(2 * np.pi * 1500 * t)])
    y = daq_chain(x, fs, quiet, np.random.default_rng(0))
    gain = np.std(y[:, 5000:], axis=1) / np.std(x[:, 5000:], axis=1)
    assert gain[0] == pytest.approx(1.0, abs=0.01)       # in band: passes
    assert gain[1] < 0.01                                # 1.5 kHz, 4-pole at 250 Hz: -62 dB
    q = IMP.accelerometer_step
    assert np.allclose(y / q, np.round(y / q), atol=1e-6)
    zero = daq_chain(np.zeros((1, 100000)), fs, IMP.replace(antialias_order=0, adc_bits=32),
                     np.random.default_rng(3))
    assert np.std(zero) == pytest.approx(IMP.accelerometer_noise_rms, rel=0.02)


def _numpy_daq_block(x, normals, fs, imp, state):
    """The DAQ chain as numpy and scipy compute it (what the compiled chain must equal)."""
    from scipy.signal import butter, sosfilt, sosfilt_zi
    x = x + normals * (imp.accelerometer_noise_rms * imp.noise_scale)
    zf = None
    if imp.antialias_order > 0 and imp.antialias_cutoff < 0.5 * fs:
        sos = butter(imp.antialias_order, imp.antialias_cutoff, fs=fs, output="sos")
        if state is None:
            state = sosfilt_zi(sos)[:, None, :] * x[None, :, 0, None]
        x, zf = sosfilt(sos, x, axis=-1, zi=state)
    half = 0.5 * imp.accelerometer_range
    x = np.clip(x, -half, half)
    if imp.accelerometer_step > 0:
        x = np.round(x / imp.accelerometer_step) * imp.accelerometer_step
    return x, zf


@pytest.mark.parametrize("imp", [IMP, IMP.replace(antialias_order=0), IMP.replace(adc_bits=32),
                                 IMP.replace(antialias_order=5, antialias_cutoff=400.0, noise_scale=3.0)],
                         ids=["shipped", "no-filter", "32-bit", "5-pole"])
def test_daq_block_is_the_numpy_chain_bit_for_bit(imp):
    """The compiled DAQ chain (rows in place, blocks with the filter state carried) gives the
    numbers of noise, scipy's sosfilt, clip and round, bit for bit, and leaves other rows alone."""
    from plant.imperfections import daq_block
    fs, n = 5000.0, 6000
    rng = np.random.default_rng(4)
    x = rng.standard_normal((6, n)) * 50.0
    x[2, 100:130] = 3000.0                        # beyond the range: clipped
    rows = [4, 2, 0]
    normals = rng.standard_normal((3, n))
    got, state = x.copy(), None
    want, wstate = np.empty((3, n)), None
    for k0, k1 in ((0, 1700), (1700, 1701), (1701, n)):
        _, state = daq_block(got[:, k0:k1], normals[:, k0:k1].copy(), fs, imp, state, rows=rows)
        want[:, k0:k1], wstate = _numpy_daq_block(x[rows, k0:k1], normals[:, k0:k1], fs, imp, wstate)
    assert np.array_equal(got[rows], want)
    assert np.array_equal(got[[1, 3, 5]], x[[1, 3, 5]])
    assert (state is None and wstate is None) or np.array_equal(state, wstate)


def test_standard_normal_rows_are_numpys_draws():
    """The compiled draws (the DAQ's accelerometer noise) are numpy's, and leave each generator
    where numpy's would."""
    from plant.imperfections import standard_normal_rows
    kids = np.random.SeedSequence([3, 1]).spawn(3)
    ours, theirs = (tuple(np.random.default_rng(c) for c in kids) for _ in range(2))
    got = np.empty((3, 50_000))
    standard_normal_rows(ours, got)
    want = np.vstack([g.standard_normal(50_000) for g in theirs])
    assert np.array_equal(got, want)
    assert [g.standard_normal() for g in ours] == [g.standard_normal() for g in theirs]


def test_daq_only_touches_accelerations():
    rig = Rig(PID.paper_road(), imperfections=NONE.replace(daq=True))
    ref = _step(rig)
    a = rig.simulate(reference=ref).outputs
    b = Rig(PID.paper_road()).simulate(reference=ref).outputs
    acc = [i for i, u in enumerate(RIG_UNITS) if u == "m/s^2"]
    other = [i for i in range(len(RIG_UNITS)) if i not in acc]
    assert np.array_equal(a.data[other], b.data[other])
    assert not np.array_equal(a.data[acc], b.data[acc])


# -- oil ---------------------------------------------------------------------------------------
def test_oil_laws():
    assert oil_viscosity(40.0, IMP) == pytest.approx(46.0, rel=1e-9)
    assert oil_viscosity(100.0, IMP) == pytest.approx(6.8, rel=1e-9)
    act = default_actuator()
    cold = actuator_at_temperature(act, IMP, 30.0)
    hot = actuator_at_temperature(act, IMP, 50.0)
    assert cold.bulk_modulus == pytest.approx(act.bulk_modulus * 1.04)
    assert hot.bulk_modulus == pytest.approx(act.bulk_modulus * 0.96)
    assert cold.viscous_friction > act.viscous_friction > hot.viscous_friction
    assert cold.leakage_coefficient < act.leakage_coefficient < hot.leakage_coefficient
    r = oil_viscosity(30.0, IMP) / 46.0
    assert cold.leakage_coefficient * cold.viscous_friction == pytest.approx(
        act.leakage_coefficient * act.viscous_friction)
    assert 1.4 < r < 1.8
    assert actuator_at_temperature(act, IMP.replace(oil=False), 30.0) is act


def test_oil_warms_run_after_run():
    rig = Rig(PID.paper_road(), imperfections=NONE.replace(oil=True, warmup_rate=2.0))
    assert rig.oil_temperature == IMP.initial_temperature
    ref = _step(rig, n=5000)          # 1 s
    r1 = rig.simulate(reference=ref)
    assert rig.oil_temperature == pytest.approx(IMP.initial_temperature + 2.0)
    beta1 = rig._act.beta
    r2 = rig.simulate(reference=ref)
    assert r1.meta["oil_temperature_c"] == IMP.initial_temperature
    assert r2.meta["oil_temperature_c"] == pytest.approx(IMP.initial_temperature + 2.0)
    assert rig._act.beta < beta1
    assert not np.array_equal(r1.outputs.data, r2.outputs.data)
    for _ in range(10):
        rig.simulate(reference=ref)
    assert rig.oil_temperature == IMP.final_temperature        # the cooler holds it
    rig.reset_oil()
    assert rig.oil_temperature == IMP.initial_temperature
    r3 = rig.simulate(reference=ref)
    assert np.array_equal(r1.outputs.data, r3.outputs.data)


# -- spool, leakage ----------------------------------------------------------------------------
def test_spool_and_leakage_reach_the_plant():
    rig = realistic_rig(PID.paper_road())
    assert rig.actuator.spool_dynamics and rig.actuator.spool_natural_frequency == IMP.spool_natural_frequency
    assert pack_actuator(rig.actuator).spool == 1.0
    tight = Rig(PID.paper_road(), imperfections=NONE.replace(leakage=True))
    assert tight.actuator.leakage_coefficient == IMP.leakage_coefficient
    ref = _step(rig)
    a = Rig(PID.paper_road(), imperfections=NONE.replace(spool=True)).simulate(reference=ref).outputs
    b = Rig(PID.paper_road()).simulate(reference=ref).outputs
    # the spool lags the command: the valve's flow, hence the plate, follows later
    assert np.abs(a["plate_FL_pos"] - b["plate_FL_pos"]).max() > 1e-6


# -- the samples of before the speed work ------------------------------------------------------
def test_the_realistic_rig_gives_the_samples_of_before_the_speed_work_bit_for_bit():
    """Noise, spool, delay, DAQ chain, warm-up, segments and an abort's ramp-down: the bytes of
    the commit before issue 24's speed work (tests/data/make_realistic_samples.py)."""
    from recorded_samples import assert_as_recorded

    assert_as_recorded("make_realistic_samples", "realistic_samples.json", "the realistic rig's samples")
