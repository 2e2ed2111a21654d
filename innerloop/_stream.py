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

The realistic rig's noise follows the one convention of a run, whatever the segments:
``rng = numpy.random.default_rng([seed, run])`` draws the feedback noise first, ``(n, 4, 3)``
sample after sample (:func:`plant.imperfections.feedback_noise`), then the accelerometer noise
of the DAQ chain, one whole record per accelerometer channel in the order of
:data:`plant.channels.RIG_CHANNELS`.  A segment draws its feedback noise from the run's
generator in order, and its DAQ noise from one generator per accelerometer channel, each a copy
of the run's generator moved to that channel's place in the stream; the anti-alias filter's state
is carried (:func:`plant.imperfections.daq_block`).  So a run in segments equals the run in one
piece: bit for bit with one segment (which is what :meth:`Rig.simulate` plays) or with the
whole drive's spline, and to rounding of the per-segment splines beyond (tests/test_rig_stream.py).
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import Any, Callable, Iterator

import numpy as np

from plant import _physics as ph
from plant.channels import RIG_CHANNELS, RIG_UNITS
from plant.drive import quintic_taylor, sample_quintic_window, sample_taylor
from plant.imperfections import ACC_CHANNEL_UNIT, daq_block, feedback_noise

from ._kernel import run_rig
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
_SKIP_CHUNK = 1 << 20       # normals drawn at a time when a generator is moved along its stream


@dataclass(frozen=True)
class RigSegment:
    """One segment of a run: control samples ``[k0, k0 + n)``.

    ``outputs`` (39, n): every channel of ``plant.channels.RIG_CHANNELS`` at the control rate
    (the realistic rig's accelerometer channels through the DAQ chain); ``reference`` (4, n): the
    load-plate references x_d (m) played."""

    k0: int
    outputs: np.ndarray
    reference: np.ndarray

    @property
    def n(self) -> int:
        return self.outputs.shape[1]


def _skip_normals(rng: np.random.Generator, count: int) -> None:
    """Move ``rng`` past ``count`` standard normal draws (drawn and dropped in chunks)."""
    while count > 0:
        m = min(count, _SKIP_CHUNK)
        rng.standard_normal(m)
        count -= m


class RigStream:
    """One run of ``rig`` over ``n`` control samples, played segment by segment.

    Built by :meth:`innerloop.Rig.stream`; ``reference_block(k0, m)`` gives the time-major
    reference (m, 4, 4) of samples ``[k0, k0 + m)``.  Iterate it once: each step runs the kernel
    on the next segment and yields a :class:`RigSegment`; a run that leaves the envelope raises
    :class:`innerloop.RigLimitError` (its time the run's; ``partial`` the samples before it when
    it happened in the first segment, else None) from the segment where it happened.  After the last segment :attr:`liftoff_time` (s, per tyre) and
    :attr:`final_state` are set.  :attr:`meta` is what :class:`innerloop.RigResult` carries.
    """

    def __init__(self, rig: Any, n: int, reference_block: Callable[[int, int], np.ndarray], *,
                 segment: int = SEGMENT_SAMPLES) -> None:
        if segment < 1 or segment % 64:
            raise ValueError(f"segment={segment} must be a positive multiple of 64 control samples")
        self.rig = rig
        self.n = int(n)
        self.segment = int(segment)
        self._reference_block = reference_block
        self.liftoff_time: np.ndarray | None = None
        self.final_state: np.ndarray | None = None
        self.extra: dict | None = None     # what the realistic rig adds to the run's meta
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
        info = np.zeros(3)
        liftoff = np.zeros(4)
        nlc_model = rig._model if rig._model is not None and isinstance(rig.controller, NLC) else None
        if imp is None:
            extra: tuple = () if nlc_model is None else (nlc_model,)
        else:
            rng = np.random.default_rng([rig.seed, rig._runs])
            self.extra = dict(rig="realistic", oil_temperature_c=temp, seed=rig.seed, run=rig._runs,
                              imperfections=imp.summary())
            rig._runs += 1
            steps = (np.array([imp.lvdt_step, imp.pressure_step, imp.pressure_step]) if imp.sensors
                     else np.zeros(3))
            n_delay = imp.delay_samples if imp.delay else 0
            delay_buf = np.tile(cs[:, 0] + rig._act.i_off, (n_delay, 1))
            model = nlc_model if nlc_model is not None else rig._nominal
            daq_rngs: list[np.random.Generator] = []
            daq_state = None
            if imp.daq:
                walker = copy.deepcopy(rng)           # the run's stream, moved past the feedback noise
                _skip_normals(walker, 12 * n if imp.sensors else 0)
                for c in range(len(ACC_INDEX)):
                    daq_rngs.append(copy.deepcopy(walker))
                    if c + 1 < len(ACC_INDEX):
                        _skip_normals(walker, n)
        try:
            for k0 in range(0, n, self.segment):
                m = min(self.segment, n - k0)
                ref = np.ascontiguousarray(self._reference_block(k0, m))
                out = np.empty((m, len(RIG_CHANNELS)))
                args = (y, ref, rig.controller.kind, gains, cs, rig._bus, rig._act, dt, rig.substeps,
                        defl, out, info, liftoff)
                if imp is None:
                    status = run_rig(*args, *extra)
                else:
                    noise = feedback_noise(imp, m, rng) if imp.sensors else np.zeros((m, 4, 3))
                    status = run_rig(*args, model, noise, steps, delay_buf)
                    if delay_buf.shape[0]:        # the kernel's slot is k % N with a local k
                        delay_buf = np.ascontiguousarray(np.roll(delay_buf, -(m % delay_buf.shape[0]), axis=0))
                n_ok = m if status == ph.STATUS_OK else int(info[2])
                out_t = out[:n_ok].T
                if imp is not None and imp.daq and n_ok > 0:
                    acc = list(ACC_INDEX)
                    normals = np.array([g.standard_normal(n_ok) for g in daq_rngs])
                    out_t[acc], daq_state = daq_block(out_t[acc], normals, rig.fs, imp, daq_state)
                if status != ph.STATUS_OK:
                    partial = (rig._result(out_t, ref[:n_ok, :, 0].T, liftoff, y, self.extra)
                               if k0 == 0 else None)
                    info[2] += k0
                    raise rig._limit_error(status, info, partial)
                yield RigSegment(k0, np.ascontiguousarray(out_t), np.ascontiguousarray(ref[:, :, 0].T))
            self.liftoff_time = liftoff / rig.fs
            self.final_state = y.copy()
        finally:
            if imp is not None:
                rig._played += n / rig.fs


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
