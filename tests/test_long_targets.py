"""Long road targets at bounded memory (issue 15): the bus simulated in segments, the target
channels resampled to the file rate as they come."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
from scipy import signal

from plant.on_road import simulate_road, simulate_road_segments
from plant.parameters import default_bus
from plant.road import paper_road, wheel_inputs
from plant.signals import StreamResampler, resample_history
from rpc.targets import DEFAULT_SPEED_MPS, SIM_INPUT_RATE, TARGET_CHANNELS, make_road_target


def _blocks(gen):
    out = []
    while True:
        try:
            out.append(next(gen)[1])
        except StopIteration as stop:
            return np.hstack(out), stop.value


def test_segmented_simulation_equals_one_shot():
    bus = default_bus()
    wi = wheel_inputs(paper_road(length_m=120.0), DEFAULT_SPEED_MPS, bus.wheelbase, fs=SIM_INPUT_RATE)
    ref = simulate_road(wi, bus=bus)
    one = ref.outputs.select(TARGET_CHANNELS).data
    whole, lift = _blocks(simulate_road_segments(wi, bus=bus, channels=TARGET_CHANNELS, segment_s=100.0))
    assert np.array_equal(whole, one)                   # one segment: the same run, bit for bit
    assert np.array_equal(lift, ref.liftoff_time)
    for seg in (1.0, 0.375):                           # state carried over many segments
        data, lift = _blocks(simulate_road_segments(wi, bus=bus, channels=TARGET_CHANNELS,
                                                    segment_s=seg))
        assert data.shape == one.shape
        assert np.max(np.abs(data - one)) <= 1e-12 * np.max(np.abs(one))
        np.testing.assert_allclose(lift, ref.liftoff_time, atol=1e-3)


def test_stream_resampler_is_resample_poly_bit_for_bit():
    rng = np.random.default_rng(3)
    for n in (900, 31726, 80003):
        x = np.cumsum(rng.standard_normal((3, n)), axis=1) + 2.0
        ref = signal.resample_poly(x, 128, 625, axis=1, window=("kaiser", 8.0), padtype="line")
        for blk in (777, 30000):
            rs = StreamResampler(5000.0, 1024.0, 3, piece=3)
            for i in range(0, n, blk):
                rs.feed(x[:, i:i + blk])
            assert np.array_equal(rs.finish(), ref)


def test_default_road_target_unchanged():
    """The default 500 m road at 55 mph gives the one-shot pipeline's target bit for bit (rpc
    compare numbers stay); in short segments it equals it to rounding."""
    bus = default_bus()
    prof = paper_road()
    wi = wheel_inputs(prof, DEFAULT_SPEED_MPS, bus.wheelbase, fs=SIM_INPUT_RATE)
    old = resample_history(simulate_road(wi, bus=bus).outputs.select(TARGET_CHANNELS), 1024.0).data
    t = make_road_target()
    n = t.responses.n_samples
    assert np.array_equal(t.responses.data, old[:, :n])
    seg = make_road_target(segment_s=2.0)
    assert np.max(np.abs(seg.responses.data - old[:, :n])) <= 1e-12 * np.max(np.abs(old))


_PEAK = """
import json, resource, sys
from rpc.targets import make_road_target
t = make_road_target(length_m=float(sys.argv[1]))
print(json.dumps({"rss_kb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss,
                  "s": t.responses.duration}))
"""


def _peak(length_m: float) -> dict:
    res = subprocess.run([sys.executable, "-c", _PEAK, str(length_m)], capture_output=True,
                         text=True, timeout=300, check=True)
    return json.loads(res.stdout.strip().splitlines()[-1])


def test_long_road_at_bounded_memory():
    """5 km (203 s at 55 mph): the one-shot run held ~3 MB per simulated second (~0.6 GB more
    than a short road); in segments the growth is a fraction of it."""
    short, long = _peak(200.0), _peak(5000.0)
    assert long["s"] > 200
    growth_mb = (long["rss_kb"] - short["rss_kb"]) / 1e3
    assert growth_mb < 0.35 * long["s"] * 3.2, (short, long)


# -- the iteration side: drives played segment by segment ------------------------------------

def _random_drive(seconds: float, fs: float = 1024.0, rms: float = 1e-3, seed: int = 3):
    from plant.channels import drive_channels
    from plant.signals import TimeHistory

    rng = np.random.default_rng(seed)
    n = int(seconds * fs)
    x = signal.sosfiltfilt(signal.butter(4, 15, fs=fs, output="sos"), rng.standard_normal((4, n)), axis=1)
    w = np.ones(n)
    r = np.arange(int(fs)) / fs
    w[:r.size] = r ** 3 * (10 - 15 * r + 6 * r * r)
    w[-r.size:] = w[:r.size][::-1]
    return TimeHistory(rms * x / x.std() * w, fs, drive_channels(), ("m",) * 4)


def test_iteration_plays_long_drives_in_segments(monkeypatch):
    """The iteration's rig (rig_simulator) plays a drive longer than a segment through
    Rig.stream in several segments, never Rig.simulate (the whole 5 kHz record), and gives the
    one-piece responses and peaks bit for bit (the whole drive's spline up to 2**18 samples)."""
    from innerloop import Rig
    from innerloop._stream import SEGMENT_SAMPLES
    from plant.channels import SPINDLE_CHANNELS
    from rpc.iteration._rig import rig_simulator

    d = _random_drive(30.0)
    simulate, rig = rig_simulator("nlc", SPINDLE_CHANNELS)
    one = rig.simulate(d)
    ref = one.responses(SPINDLE_CHANNELS, d.fs, d.n_samples)

    def refuse(*_a, **_k):
        raise AssertionError("the iteration played the drive in one piece")

    streams = []
    orig = Rig.stream

    def spy(self, *a, **k):
        streams.append(orig(self, *a, **k))
        return streams[-1]

    monkeypatch.setattr(Rig, "simulate", refuse)
    monkeypatch.setattr(Rig, "stream", spy)
    out = simulate(d)
    assert len(streams) == 1 and streams[0].n > SEGMENT_SAMPLES      # two segments at least
    assert streams[0].final_state is not None                         # played to the end
    assert np.array_equal(out.data, ref.data) and out.names == SPINDLE_CHANNELS
    cur = np.abs(one.outputs.select([f"valve_{c}_current" for c in ("FL", "FR", "RR", "RL")]).data)
    assert out.meta["max_current_a"] == [float(v) for v in cur.max(axis=1)]


_PLAY_PEAK = """
import json, resource, sys
import numpy as np
sys.path.insert(0, sys.argv[2])
from test_long_targets import _random_drive
from plant.channels import SPINDLE_CHANNELS
from rpc.iteration._rig import rig_simulator
simulate, rig = rig_simulator("nlc", SPINDLE_CHANNELS)
out = simulate(_random_drive(float(sys.argv[1])))
print(json.dumps({"rss_kb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss, "s": out.duration}))
"""


def test_long_drive_at_bounded_memory():
    """A 300 s drive played by the iteration's rig: in one piece the run held ~2.2 MB per played
    second (39 channels and the reference at 5 kHz: ~0.6 GB more than a 30 s drive); in segments
    the growth is the drive and the responses at 1024 Hz (~0.07 MB/s), well below a quarter."""
    from pathlib import Path

    here = str(Path(__file__).parent)

    def peak(seconds):
        res = subprocess.run([sys.executable, "-c", _PLAY_PEAK, str(seconds), here], capture_output=True,
                             text=True, timeout=300, check=True)
        return json.loads(res.stdout.strip().splitlines()[-1])

    short, long = peak(30.0), peak(300.0)
    growth_mb = (long["rss_kb"] - short["rss_kb"]) / 1e3
    assert long["s"] == 300.0
    assert growth_mb < 0.25 * (long["s"] - short["s"]) * 2.2, (short, long)


def test_iteration_memory_guard(monkeypatch):
    """rpc iterate's estimate is the segmented cost (0.4 GB + 1 MB per second of target, measured
    0.85 GB at 10 min and 3.44 GB at 60 min), not the 5 kHz one; above half the available memory
    the target is refused with one line naming both numbers."""
    import pytest

    from plant.errors import InputError
    from rpc._guard import check_iteration_seconds, iteration_bytes, simulation_bytes

    assert iteration_bytes(600) == pytest.approx(1.0e9) and iteration_bytes(3600) == pytest.approx(4.0e9)
    assert iteration_bytes(3600) < 0.4 * simulation_bytes(3600)
    monkeypatch.setenv("RPC_MEMORY_BYTES", "9e9")
    check_iteration_seconds(3600, "a 3600 s target")                 # 4.0 GB <= 4.5 GB
    monkeypatch.setenv("RPC_MEMORY_BYTES", "4e9")
    with pytest.raises(InputError, match=r"a 3600 s target .* needs about 4 GB of memory, more than half of the 4 GB"):
        check_iteration_seconds(3600, "a 3600 s target")
