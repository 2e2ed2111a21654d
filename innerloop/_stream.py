"""A rig run fed and recorded segment by segment, at memory bounded by the segment.

:meth:`innerloop.Rig.stream` returns a :class:`RigStream`; iterating it yields one
:class:`RigSegment` per segment of :data:`SEGMENT_SAMPLES` control samples.  Everything the
compiled kernel carries from one sample to the next is carried across segment boundaries: the
plant state ``y``, the controller states ``cs`` (last current, PID integrator, tared Delta-p),
the realistic rig's control-delay line (rolled so that its slots follow the global sample index)
and the lift-off counters; the kernel's full NaN check runs every 64 samples, so segments are
multiples of 64 samples and that check falls on the same samples.  The reference (x_d and three
derivatives) of each segment comes from the quintic spline of the whole drive up to
:data:`WHOLE_SPLINE_SAMPLES` drive samples, beyond from a quintic spline of the drive over the
segment plus :data:`plant.drive.SPLINE_CONTEXT` samples each side
(:func:`plant.drive.sample_quintic_window`).

The realistic rig's noise follows the one convention of a run, whatever the segments: from
``seq = numpy.random.SeedSequence([seed, run])``, the feedback noise is drawn from
``default_rng(seq)`` ``(n, 4, 3)`` sample after sample (:func:`plant.imperfections.feedback_noise`;
the kernel draws each sample's 12 standard normals as it plays it and scales them), and the
accelerometer noise of the DAQ chain of
accelerometer channel c (in the order of :data:`plant.channels.RIG_CHANNELS`) from
``default_rng(seq.spawn(n_acc)[c])``, the next m draws per segment; the anti-alias filter's
state is carried (:func:`plant.imperfections.daq_block`).  No stream is drawn twice or skipped
along, and an abort's ramp-down continues every stream.  So a run in segments equals the run in
one piece: bit for bit with one segment (which is what :meth:`Rig.simulate` plays) or with the
whole drive's spline, and to rounding of the per-segment splines beyond (tests/test_rig_stream.py).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Iterator

import numpy as np

from plant import _physics as ph
from plant.channels import RIG_CHANNELS, RIG_UNITS
from plant.drive import quintic_taylor, sample_quintic_window, sample_taylor
from plant.imperfections import ACC_CHANNEL_UNIT, daq_block, feedback_noise_rms, standard_normal_rows

from ._kernel import STATUS_ABORT, run_rig
from .controllers import NLC
from .references import control_samples

__all__ = ["RigStream", "RigSegment", "SEGMENT_SAMPLES", "WHOLE_SPLINE_SAMPLES", "ACC_INDEX",
           "drive_reference"]

#: Control samples per segment: 2**17 (26.2 s at 5 kHz), a multiple of 64 (the kernel's full
#: state check).  About 70 MB of reference, outputs and noise per segment.
SEGMENT_SAMPLES = 2 ** 17
#: Indices of the accelerometer channels (the DAQ chain's) in RIG_CHANNELS.
ACC_INDEX = tuple(i for i, u in enumerate(RIG_UNITS) if u == ACC_CHANNEL_UNIT)
#: Drive samples up to which the reference's spline is built once for the whole drive (4.3 min
#: at 1024 Hz; its Taylor table is 192 bytes per drive sample, 50 MB), so that a run in
#: segments is the run in one piece bit for bit; beyond, one spline per segment.
WHOLE_SPLINE_SAMPLES = 2 ** 18


@dataclass(frozen=True)
class RigSegment:
    """One segment of a run: control samples ``[k0, k0 + n)``.

    ``outputs`` (39, n): every channel of ``plant.channels.RIG_CHANNELS`` at the control rate
    (the realistic rig's accelerometer channels through the DAQ chain); ``reference`` (4, n): the
    load-plate references x_d (m) played.  Both are views of what the kernel read and wrote
    (channel-major, not necessarily contiguous): a segment copies nothing."""

    k0: int
    outputs: np.ndarray
    reference: np.ndarray

    @property
    def n(self) -> int:
        return self.outputs.shape[1]


class RigStream:
    """One run of ``rig`` over ``n`` control samples, played segment by segment.

    Built by :meth:`innerloop.Rig.stream`; ``reference_block(k0, m)`` gives the time-major
    reference (m, 4, 4) of samples ``[k0, k0 + m)``.  Iterate it once: each step runs the kernel
    on the next segment and yields a :class:`RigSegment`; a run that leaves the envelope raises
    :class:`innerloop.RigLimitError` (its time the run's; ``partial`` the samples before it when
    it happened in the first segment, else None) from the segment where it happened.

    With ``abort`` (:class:`innerloop.AbortLevels`) the kernel checks the levels at every sample
    of every segment; when one is left, the stream yields the segment up to and including that
    sample, then the ramp-down to rest from the next sample (:meth:`innerloop.Rig.
    _ramp_reference`, one more segment, every state carried as between segments) and raises
    :class:`innerloop.RigAbortError` (``partial`` None: the caller keeps what it needs of the
    segments; ``meta["abort"]`` says where it happened).  After the last segment, or the stop,
    :attr:`liftoff_time` (s, per tyre) and :attr:`final_state` are set.  :attr:`meta` is what
    :class:`innerloop.RigResult` carries.
    """

    def __init__(self, rig: Any, n: int, reference_block: Callable[[int, int], np.ndarray], *,
                 segment: int = SEGMENT_SAMPLES, abort: Any = None) -> None:
        if segment < 1 or segment % 64:
            raise ValueError(f"segment={segment} must be a positive multiple of 64 control samples")
        self.rig = rig
        self.n = int(n)
        self.segment = int(segment)
        self.abort = abort if abort else None
        self._reference_block = reference_block
        self.liftoff_time: np.ndarray | None = None
        self.final_state: np.ndarray | None = None
        self.extra: dict | None = None     # what the realistic rig (and an abort) adds to the meta
        self._started = False

    @property
    def meta(self) -> dict:
        """The run's metadata (:class:`innerloop.RigResult` ``meta``; complete once played)."""
        return self.rig._meta(self.extra)

    def __iter__(self) -> Iterator[RigSegment]:
        if self._started:
            raise RuntimeError("a RigStream is played once")
        self._started = True
        return self._segments()

    def _segments(self) -> Iterator[RigSegment]:
        rig, n = self.rig, self.n
        imp = rig.imperfections
        temp = None
        if imp is not None:
            temp = rig.oil_temperature
            rig._set_temperature(temp)
        eq = rig.equilibrium()
        y = eq.y.copy()
        cs = rig._initial_controller_state(eq)
        gains = np.ascontiguousarray(rig.controller.gains())
        defl = np.ascontiguousarray(eq.deflection)
        dt = 1.0 / rig.fs
        liftoff = np.zeros(4)
        packed = None if self.abort is None else np.ascontiguousarray(self.abort.packed())
        nlc_model = rig._model if rig._model is not None and isinstance(rig.controller, NLC) else None
        acc = np.array(ACC_INDEX)
        daq = imp is not None and imp.daq
        daq_state = None
        delay: list[np.ndarray] = []          # the realistic rig's delay line (rolled, so rebound)
        if imp is not None:
            seq = np.random.SeedSequence([rig.seed, rig._runs])
            rng = np.random.default_rng(seq)              # the feedback noise
            daq_rngs = tuple(np.random.default_rng(c) for c in seq.spawn(len(ACC_INDEX))) if daq else ()
            self.extra = dict(rig="realistic", oil_temperature_c=temp, seed=rig.seed, run=rig._runs,
                              imperfections=imp.summary())
            rig._runs += 1
            steps = (np.array([imp.lvdt_step, imp.pressure_step, imp.pressure_step]) if imp.sensors
                     else np.zeros(3))
            n_delay = imp.delay_samples if imp.delay else 0
            delay.append(np.tile(cs[:, 0] + rig._act.i_off, (n_delay, 1)))
            model = nlc_model if nlc_model is not None else rig._nominal
            fb_rms = feedback_noise_rms(imp)
            # the kernel draws the feedback noise from rng as it plays (fb_rng); without the
            # transducers it reads zero noise
            noise = np.zeros((1, 4, 3)) if imp.sensors else None
        played = 0

        def run(ref: np.ndarray, out: np.ndarray, info: np.ndarray, check: bool) -> int:
            """The kernel on ``ref`` from the carried states; returns its status."""
            nonlocal played
            m = ref.shape[0]
            args = (y, ref, rig.controller.kind, gains, cs, rig._bus, rig._act, dt, rig.substeps,
                    defl, out, info, liftoff)
            if imp is None:
                if check and packed is not None:
                    status = run_rig(*args, nlc_model, None, None, None, packed)
                else:
                    status = run_rig(*args) if nlc_model is None else run_rig(*args, nlc_model)
            else:
                if imp.sensors:   # the run's feedback noise, drawn by the kernel sample after sample
                    status = run_rig(*args, model, noise, steps, delay[0], packed if check else None,
                                     fb_rms, rng)
                else:
                    status = run_rig(*args, model, np.zeros((m, 4, 3)), steps, delay[0],
                                     packed if check else None, fb_rms)
            k = m if status == ph.STATUS_OK else int(info[2])
            played += k
            if imp is not None and delay[0].shape[0]:   # the kernel's slot is k % N with a local k
                delay[0] = np.ascontiguousarray(np.roll(delay[0], -(k % delay[0].shape[0]), axis=0))
            return status

        def record(out: np.ndarray, k: int) -> np.ndarray:
            """Channel-major outputs of the first ``k`` samples, the accelerometers measured."""
            nonlocal daq_state
            o = out[:k].T       # channel-major view, no transposed copy (see _outputs)
            if daq and k > 0:
                normals = np.empty((len(daq_rngs), k))
                standard_normal_rows(daq_rngs, normals)     # row c from generator c
                _, daq_state = daq_block(o, normals, rig.fs, imp, daq_state, rows=acc)   # in place
            return o

        def stop() -> None:
            self.liftoff_time = liftoff / rig.fs
            self.final_state = y.copy()

        try:
            info = np.zeros(3)
            for k0 in range(0, n, self.segment):
                m = min(self.segment, n - k0)
                ref = np.ascontiguousarray(self._reference_block(k0, m))
                out = _outputs(m, imp is not None)
                status = run(ref, out, info, True)
                n_ok = m if status == ph.STATUS_OK else int(info[2])
                if status == STATUS_ABORT:
                    yield RigSegment(k0, record(out, n_ok), ref[:n_ok, :, 0].T)
                    yield from self._ramp_down(k0 + n_ok, ref, n_ok, info, run, record, stop)
                    return
                out_t = record(out, n_ok)
                if status != ph.STATUS_OK:
                    stop()
                    partial = (rig._result(out_t, ref[:n_ok, :, 0].T, liftoff, y, self.extra)
                               if k0 == 0 else None)
                    info[2] += k0
                    raise rig._limit_error(status, info, partial)
                yield RigSegment(k0, out_t, ref[:, :, 0].T)
            stop()
        finally:
            if imp is not None:
                rig._played += played / rig.fs

    def _ramp_down(self, g: int, ref: np.ndarray, n_ok: int, info: np.ndarray, run: Callable,
                   record: Callable, stop: Callable) -> Iterator[RigSegment]:
        """After an abort at sample ``g - 1`` of the run (``n_ok`` samples into the segment
        ``ref``): the ramp-down from the command at sample ``g``, then the abort's error."""
        rig = self.rig
        if n_ok < ref.shape[0]:
            start = ref[n_ok]
        else:                                  # the next sample is the next segment's first
            start = self._reference_block(g, 1)[0] if g < self.n else ref[-1]
        ramp, ramp_s = rig._ramp_reference(start[:, :3], self.abort)
        out = _outputs(ramp.shape[0], rig.imperfections is not None)
        info2 = np.zeros(3)
        status2 = run(ramp, out, info2, False)
        m = ramp.shape[0] if status2 == ph.STATUS_OK else int(info2[2])
        self.extra = dict(self.extra or {}, abort=rig._abort_meta(self.abort, info, g, ramp_s))
        yield RigSegment(g, record(out, m), ramp[:m, :, 0].T)
        stop()
        raise rig._abort_error(self.abort, info, g, status2, info2, ramp_s)


def _outputs(m: int, realistic: bool) -> np.ndarray:
    """The kernel's time-major output array (m, 39), which the segment reads channel-major
    (``out.T``, a view).  The realistic rig's is the transpose of a channel-major (39, m) array
    (numba compiles the F-ordered layout): its DAQ chain then works on contiguous rows, where a
    gather of the 9 accelerometer rows from a time-major record costs as much as transposing the
    whole record (25-40 ms per 30 s); the ideal rig keeps the time-major array (no DAQ; on it
    both layouts measured within the machine's noise)."""
    return np.empty((len(RIG_CHANNELS), m)).T if realistic else np.empty((m, len(RIG_CHANNELS)))


def drive_reference(data: np.ndarray, fs: float, fs_ctrl: float) -> tuple[int, Callable[[int, int], np.ndarray]]:
    """The control samples of a drive (4, n) at ``fs`` (as :func:`innerloop.references.
    reference_time_major` counts them) and its reference blocks ``block(k0, m)`` (m, 4, 4).

    A drive up to :data:`WHOLE_SPLINE_SAMPLES` samples has its quintic spline built once and
    evaluated block by block (the same numbers as the whole record's reference, bit for bit); a
    longer one gets a spline per block (:func:`plant.drive.sample_quintic_window`: equal to
    rounding, memory bounded by the block)."""
    n_ctrl = control_samples(data.shape[1], fs, fs_ctrl)
    if data.shape[1] <= WHOLE_SPLINE_SAMPLES:
        breaks, coef = quintic_taylor(data, fs)

        def block(k0: int, m: int) -> np.ndarray:
            return sample_taylor(breaks, coef, fs_ctrl, k0, m)
    else:
        def block(k0: int, m: int) -> np.ndarray:
            return sample_quintic_window(data, fs, fs_ctrl, k0, m)

    return n_ctrl, block
