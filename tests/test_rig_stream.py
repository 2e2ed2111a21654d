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
