"""The rig played in segments (innerloop.Rig.stream) equals the rig played in one piece.

Tolerances: with one segment the stream *is* what Rig.simulate runs, and with several segments
on the whole drive's spline (drives up to WHOLE_SPLINE_SAMPLES) every state is carried, so both
are bit for bit.  A longer drive gets a spline per segment over the segment plus 128 drive
samples each side, which differs from the whole drive's spline by rounding (~1e-16 relative),
and the closed loop carries that through: 1e-9 of each channel's range bounds it with margin
(measured ~5e-13); the tests force that path with WHOLE_SPLINE_SAMPLES = 0."""

import dataclasses

import numpy as np
import pytest
from scipy.signal import butter, sosfiltfilt

from innerloop import NLC, PID, RigLimitError, make_rig, realistic_rig
from innerloop._stream import SEGMENT_SAMPLES
from plant.channels import drive_channels
from plant.imperfections import default_imperfections
from plant.signals import TimeHistory

FS = 1024.0


def drive(seconds=4.0, rms=2e-3, seed=1):
    """A band-limited random drive (4, n) at rest at both ends (m)."""
    rng = np.random.default_rng(seed)
    n = int(seconds * FS)
    x = sosfiltfilt(butter(4, 20, fs=FS, output="sos"), rng.standard_normal((4, n)), axis=1)
    r = np.arange(512) / 512
    w = np.ones(n)
    w[:512] = r ** 3 * (10 - 15 * r + 6 * r * r)
    w[-512:] = w[:512][::-1]
    return TimeHistory(rms * x / x.std() * w, FS, drive_channels(), ("m",) * 4)


def played(stream):
    segs = list(stream)
    return np.hstack([s.outputs for s in segs]), np.hstack([s.reference for s in segs]), segs


def close(a, b):
    scale = np.maximum(np.ptp(b, axis=1, keepdims=True), 1e-30)
    return np.max(np.abs(a - b) / scale)


@pytest.fixture(params=["whole", "window"])
def spline(request, monkeypatch):
    """The reference's spline: the whole drive's (runs in segments bit for bit) or per segment."""
    if request.param == "window":
        monkeypatch.setattr("innerloop._stream.WHOLE_SPLINE_SAMPLES", 0)
    return request.param


def same(a, b, spline):
    return np.array_equal(a, b) if spline == "whole" else close(a, b) < 1e-9


@pytest.mark.parametrize("ctrl", [NLC.paper_road, PID.paper_road])
def test_segments_equal_one_piece_ideal(ctrl, spline):
    d = drive()
    one = make_rig(ctrl(), "ideal").simulate(d)
    rig = make_rig(ctrl(), "ideal")
    stream = rig.stream(d, segment=64 * 97)           # 6208 samples: 4 segments, the last short
    out, ref, segs = played(stream)
    assert len(segs) == 4 and [s.k0 for s in segs] == [0, 6208, 12416, 18624]
    assert out.shape == one.outputs.data.shape
    assert same(out, one.outputs.data, spline)
    assert same(ref, one.reference.data, spline)
    np.testing.assert_allclose(stream.liftoff_time, one.liftoff_time)
    np.testing.assert_allclose(stream.final_state, one.final_state, rtol=1e-9, atol=1e-12)


def test_one_segment_is_simulate_bit_for_bit():
    d = drive()
    one = make_rig(NLC.paper_road(), "ideal").simulate(d)
    out, _, segs = played(make_rig(NLC.paper_road(), "ideal").stream(d))
    assert len(segs) == 1 and d.duration * 5000 < SEGMENT_SAMPLES
    assert np.array_equal(out, one.outputs.data)


@pytest.mark.parametrize("ctrl", [PID.paper_road])
def test_segments_equal_one_piece_realistic(ctrl, spline):
    """The realistic rig: feedback noise, quantisation, control delay, the DAQ chain's noise and
    filter state and the oil's run counter carried across segments (two runs: the second draws
    new noise at a warmer oil)."""
    d = drive()
    a = make_rig(ctrl(), "realistic")
    b = make_rig(ctrl(), "realistic")
    assert a.imperfections.delay and a.imperfections.daq and a.imperfections.sensors
    for run in range(2):
        one = a.simulate(d)
        stream = b.stream(d, segment=64 * 97)
        out, _, segs = played(stream)
        assert len(segs) == 4
        assert stream.meta["run"] == run == one.meta["run"]
        assert stream.meta["oil_temperature_c"] == one.meta["oil_temperature_c"]
        assert same(out, one.outputs.data, spline)
    # the noise is the run's own: a segment boundary that dropped or repeated draws would show
    # as a difference of the order of the noise (1e-3 of the range), far above the tolerance
    assert a.oil_temperature == b.oil_temperature


def test_delay_line_follows_the_global_sample(spline):
    """A segment length that is not a multiple of the delay keeps the delay line in order."""
    d = drive(seconds=2.0)
    imp = dataclasses.replace(default_imperfections(), delay_samples=3)
    a = realistic_rig(PID.paper_road(), imp)
    assert a.imperfections.delay and (64 * 5) % 3
    out, _, _ = played(realistic_rig(PID.paper_road(), imp).stream(d, segment=64 * 5))
    assert same(out, a.simulate(d).outputs.data, spline)


def test_limit_error_time_is_the_runs():
    """A run that leaves the envelope in a later segment names the run's time, not the segment's."""
    d = drive(seconds=3.0, rms=0.05)
    with pytest.raises(RigLimitError) as one:
        make_rig(NLC.paper_road(), "ideal").simulate(d)
    with pytest.raises(RigLimitError) as seg:
        list(make_rig(NLC.paper_road(), "ideal").stream(d, segment=64))
    assert seg.value.time == pytest.approx(one.value.time, abs=2e-4) and seg.value.time > 64 / 5000
    assert seg.value.kind == one.value.kind and seg.value.corner == one.value.corner


def test_segment_must_be_a_multiple_of_64():
    with pytest.raises(ValueError, match="multiple of 64"):
        make_rig(NLC.paper_road(), "ideal").stream(drive(), segment=100)


def test_play_drive_keeps_what_simulate_gives(monkeypatch):
    """play_drive (the iteration's rig): one segment gives simulate's responses and peaks exactly,
    several the same to rounding; the current/force peaks and their times are those of the whole
    record at the control rate."""
    from innerloop import play_drive
    from innerloop.rig import actuator_force
    from plant.channels import CORNERS

    d = drive()
    chans = ["spindle_FL_acc", "spindle_RR_acc", "body_bounce_acc"]
    rig = make_rig(PID.paper_road(), "ideal")
    full = rig.simulate(d)
    ref = full.responses(chans, d.fs, d.n_samples)
    o = full.outputs
    cur = np.array([np.abs(o[f"valve_{c}_current"]) for c in CORNERS])
    force = np.array([np.abs(actuator_force(rig.actuator, o[f"chamber_{c}_pb"], o[f"chamber_{c}_pt"]))
                      for c in CORNERS])
    one = play_drive(rig, d, chans)
    assert np.array_equal(one.responses.data, ref.data) and one.responses.names == tuple(chans)
    assert one.responses.units == ref.units and one.responses.n_samples == d.n_samples
    assert np.array_equal(one.max_current_a, cur.max(axis=1))
    assert np.array_equal(one.max_current_time_s, np.argmax(cur, axis=1) / o.fs)
    assert np.array_equal(one.max_force_n, force.max(axis=1))
    assert np.array_equal(one.max_force_time_s, np.argmax(force, axis=1) / o.fs)
    many = play_drive(rig, d, chans, segment=64 * 50)      # the whole drive's spline: exact
    assert np.array_equal(many.responses.data, ref.data)
    assert np.array_equal(many.max_current_time_s, one.max_current_time_s)
    monkeypatch.setattr("innerloop._stream.WHOLE_SPLINE_SAMPLES", 0)
    many = play_drive(rig, d, chans, segment=64 * 50)      # a spline per segment: to rounding
    assert close(many.responses.data, ref.data) < 1e-9
    np.testing.assert_allclose(many.max_current_a, one.max_current_a, rtol=1e-9)
    np.testing.assert_allclose(many.max_force_n, one.max_force_n, rtol=1e-9)
    np.testing.assert_allclose(many.max_current_time_s, one.max_current_time_s, atol=1e-12)


def _second_segment_level(full, channel, seg):
    """A level on ``channel`` that the unchecked run ``full`` first leaves inside samples
    [seg, 2 seg) (the second segment), and that sample."""
    a = np.abs(full.outputs[channel])
    level = 1.02 * float(a[:seg].max())
    k0 = int(np.flatnonzero(a > level)[0])
    assert seg <= k0 < 2 * seg, k0
    return level, k0


def _rising_drive(seconds=4.0):
    """A drive whose amplitude grows along it, so a level is first left late in the drive."""
    d = drive(seconds)
    grow = np.linspace(0.2, 1.0, d.n_samples)
    return TimeHistory(d.data * grow, d.fs, d.names, d.units)


@pytest.mark.parametrize("rig_name", ["ideal", "realistic"])
def test_abort_in_the_second_segment_ramps_down_at_the_right_time(rig_name):
    """Rig.stream and play_drive with abort levels: a level first left in the second segment
    stops the run at that sample (the one-piece checked run's, bit for bit; on the realistic
    rig too, the noise streams being the run's whatever the segments), the stream yields the
    second segment up to and including it, then the ramp-down from the next sample, and
    raises RigAbortError; play_drive keeps the channels, the plates and the command through the
    ramp-down, ending at rest."""
    from innerloop import AbortLevels, RigAbortError, play_drive
    from plant.channels import PLATE_CHANNELS, RIG_CHANNELS

    seg = 64 * 64                                           # 0.82 s at 5 kHz
    d = _rising_drive()
    ch = "spindle_RR_acc"

    def new_rig():
        return make_rig(PID.paper_road(), rig_name, seed=5)

    level, k0 = _second_segment_level(new_rig().simulate(d), ch, seg)
    if rig_name == "realistic":     # the kernel checks the true acceleration, not the DAQ's
        k0 = None
    levels = AbortLevels({ch: level}, ramp_s=0.2, hold_s=0.5)
    n_ramp = int(round(0.7 * 5000.0)) + 1
    with pytest.raises(RigAbortError) as one:              # the checked run in one piece
        new_rig().simulate(d, abort=levels)
    p = one.value.partial
    k_stop = p.meta["abort"]["sample"]
    assert seg <= k_stop < 2 * seg
    if k0 is not None:
        assert k_stop == k0
    assert p.outputs.n_samples == k_stop + 1 + n_ramp

    stream = new_rig().stream(d, segment=seg, abort=levels)
    segs = []
    with pytest.raises(RigAbortError) as ei:
        segs.extend(stream)
    e = ei.value
    assert e.channel == ch and e.partial is None
    assert e.time == pytest.approx(k_stop / 5000.0, abs=1e-12) == one.value.time
    assert [(s.k0, s.n) for s in segs] == [(0, seg), (seg, k_stop + 1 - seg), (k_stop + 1, n_ramp)]
    assert stream.meta["abort"]["ramp_start_sample"] == k_stop + 1
    o = np.hstack([s.outputs for s in segs])
    assert np.array_equal(o, p.outputs.data)                # up to the abort and through the ramp
    assert np.array_equal(np.hstack([s.reference for s in segs]), p.reference.data)
    assert np.all(segs[-1].reference[:, -int(0.5 * 5000.0):] == 0.0)   # the command at rest

    with pytest.raises(RigAbortError) as pe:
        play_drive(new_rig(), d, [ch], segment=seg, abort=levels)
    q = pe.value.partial
    assert pe.value.time == e.time and q.recorded_s == pytest.approx(p.outputs.duration)
    assert q.responses.names == (ch,) + tuple(PLATE_CHANNELS)
    assert np.array_equal(q.last_outputs, p.outputs.data[:, -1])
    keep = p.responses([ch, *PLATE_CHANNELS], d.fs)        # the whole record resampled
    m = min(keep.n_samples, q.responses.n_samples)
    assert abs(keep.n_samples - q.responses.n_samples) <= 1 and m >= (k_stop + n_ramp) * d.fs / 5000.0
    assert close(q.responses.data[:, :m], keep.data[:, :m]) < 1e-9
    np.testing.assert_allclose(q.reference.data[:, -int(0.2 * d.fs):], 0.0, atol=1e-9)
    tol = 2e-4 if rig_name == "ideal" else 5e-4    # PID near rest 0.5 s after the ramp (measured 8e-5 ideal)
    assert max(abs(float(q.last_outputs[RIG_CHANNELS.index(c)])) for c in PLATE_CHANNELS) < tol
