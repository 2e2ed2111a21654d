"""Named, unit-carrying multichannel time histories.

Every signal in the toolkit travels as a :class:`TimeHistory`: a
``(n_channels, n_samples)`` array (time last, see ``docs/conventions.md``),
its sample rate ``fs`` in Hz, one name and one unit per channel, and a
free-form metadata mapping.  Simulators return them, file readers and
writers take and give them, identification and iteration consume them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from .errors import ToolkitError

__all__ = ["TimeHistory", "SignalError", "resample_history", "fit_length"]


class SignalError(ToolkitError, ValueError):
    """A time history is malformed (shape, sample rate, names, values)."""


@dataclass(frozen=True)
class TimeHistory:
    """A multichannel, uniformly sampled time history.

    Parameters
    ----------
    data : ndarray, shape (n_channels, n_samples)
        Samples in the units of ``units`` (SI unless a unit says otherwise).
    fs : float
        Sample rate in Hz (> 0).
    names : sequence of str, length n_channels
        Unique channel names, e.g. ``"spindle_FL_acc"``.
    units : sequence of str, length n_channels
        Unit of each channel, e.g. ``"m/s^2"``.
    t0 : float, optional
        Time of the first sample in s (default 0).
    meta : mapping, optional
        Free-form metadata (road, speed, parameter file and hash, ...).

    Attributes
    ----------
    n_channels, n_samples : int
    duration : float
        ``n_samples / fs`` in s.
    time : ndarray, shape (n_samples,)
        Sample times in s from ``t0``.

    Examples
    --------
    >>> import numpy as np
    >>> th = TimeHistory(np.zeros((2, 1024)), 1024.0, ("spindle_FL_acc", "spindle_FR_acc"),
    ...                  ("m/s^2", "m/s^2"))
    >>> th.n_channels, th.duration, th.unit("spindle_FR_acc")
    (2, 1.0, 'm/s^2')
    >>> th.select(["spindle_FR_acc"]).names
    ('spindle_FR_acc',)
    """

    data: np.ndarray
    fs: float
    names: tuple[str, ...]
    units: tuple[str, ...]
    t0: float = 0.0
    meta: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        data = np.asarray(self.data, dtype=float)
        if data.ndim == 1:
            data = data[np.newaxis, :]
        if data.ndim != 2:
            raise SignalError(f"data must be (n_channels, n_samples), got shape {data.shape}")
        names = tuple(str(n) for n in self.names)
        units = tuple(str(u) for u in self.units)
        fs = float(self.fs)
        if not np.isfinite(fs) or fs <= 0:
            raise SignalError(f"fs={self.fs!r} must be a positive, finite sample rate in Hz")
        if len(names) != data.shape[0]:
            raise SignalError(f"{len(names)} channel names for {data.shape[0]} channels")
        if len(units) != data.shape[0]:
            raise SignalError(f"{len(units)} channel units for {data.shape[0]} channels")
        if len(set(names)) != len(names):
            dup = sorted({n for n in names if names.count(n) > 1})
            raise SignalError(f"duplicate channel names: {dup}")
        object.__setattr__(self, "data", data)
        object.__setattr__(self, "fs", fs)
        object.__setattr__(self, "names", names)
        object.__setattr__(self, "units", units)
        object.__setattr__(self, "t0", float(self.t0))
        object.__setattr__(self, "meta", dict(self.meta))

    # -- shape -----------------------------------------------------------
    @property
    def n_channels(self) -> int:
        return self.data.shape[0]

    @property
    def n_samples(self) -> int:
        return self.data.shape[1]

    @property
    def duration(self) -> float:
        """Record length in s (n_samples / fs)."""
        return self.n_samples / self.fs

    @property
    def time(self) -> np.ndarray:
        """Sample times in s, shape (n_samples,)."""
        return self.t0 + np.arange(self.n_samples) / self.fs

    # -- channel access --------------------------------------------------
    def index(self, name: str) -> int:
        """Position of channel ``name``; raises KeyError naming the known channels."""
        try:
            return self.names.index(name)
        except ValueError:
            raise KeyError(f"unknown channel {name!r}; known: {', '.join(self.names)}") from None

    def __getitem__(self, name: str) -> np.ndarray:
        """Samples of one channel by name, shape (n_samples,)."""
        return self.data[self.index(name)]

    def unit(self, name: str) -> str:
        return self.units[self.index(name)]

    def select(self, names: Iterable[str]) -> "TimeHistory":
        """A TimeHistory holding only ``names``, in that order: this one itself when ``names`` are
        its own channels in its order (a TimeHistory is a value; a long record is not copied)."""
        names = list(names)
        if tuple(names) == self.names:
            return self
        idx = [self.index(n) for n in names]
        return TimeHistory(self.data[idx], self.fs, tuple(names),
                           tuple(self.units[i] for i in idx), self.t0, self.meta)

    def with_meta(self, **meta: Any) -> "TimeHistory":
        """A copy with ``meta`` merged into the metadata."""
        merged = dict(self.meta)
        merged.update(meta)
        return TimeHistory(self.data, self.fs, self.names, self.units, self.t0, merged)

    def check_finite(self, what: str = "signal") -> None:
        """Raise SignalError naming the first channel holding NaN or Inf."""
        bad = ~np.isfinite(self.data)
        if bad.any():
            ch, k = np.argwhere(bad)[0]
            raise SignalError(f"{what}: channel {self.names[ch]!r} has a non-finite value "
                              f"at sample {k} (t = {self.t0 + k / self.fs:.4f} s)")

    @staticmethod
    def stack(histories: Sequence["TimeHistory"]) -> "TimeHistory":
        """Channels of several histories with equal fs and length, side by side."""
        if not histories:
            raise SignalError("nothing to stack")
        fs = histories[0].fs
        n = histories[0].n_samples
        for h in histories:
            if h.fs != fs or h.n_samples != n:
                raise SignalError("stacked histories need equal fs and length")
        meta: dict[str, Any] = {}
        for h in histories:
            meta.update(h.meta)
        return TimeHistory(np.vstack([h.data for h in histories]), fs,
                           sum((h.names for h in histories), ()),
                           sum((h.units for h in histories), ()), histories[0].t0, meta)


def _rational_factor(fs_in: float, fs_out: float) -> tuple[int, int]:
    """(up, down) with fs_out / fs_in = up / down, down <= 1000; SignalError otherwise."""
    from fractions import Fraction

    frac = Fraction(fs_out / fs_in).limit_denominator(1000)
    if frac <= 0 or abs(float(frac) - fs_out / fs_in) > 1e-9:
        raise SignalError(f"cannot resample {fs_in:g} Hz to {fs_out:g} Hz with a rational factor")
    return frac.numerator, frac.denominator


def _resample_poly(x: np.ndarray, up: int, down: int) -> np.ndarray:
    """The toolkit's resampling of (n_channels, n) along time: scipy's polyphase FIR, Kaiser
    window beta 8, the record's ends padded with the line through them."""
    from scipy import signal

    return signal.resample_poly(x, up, down, axis=1, window=("kaiser", 8.0), padtype="line")


def resample_history(th: TimeHistory, fs: float) -> TimeHistory:
    """``th`` resampled to ``fs`` Hz by a zero-phase polyphase FIR (scipy ``resample_poly``).

    The anti-alias filter is scipy's Kaiser-windowed sinc (beta 8: stop-band below -80 dB) with its
    cut-off at the lower Nyquist frequency; e.g. 5000 Hz -> 1024 Hz (factor 128/625).  The ratio must
    be rational with a denominator up to 1000.
    """
    up, down = _rational_factor(th.fs, fs)
    data = _resample_poly(th.data, up, down)
    meta = dict(th.meta)
    meta["resampled_from_hz"] = th.fs
    return TimeHistory(data, fs, th.names, th.units, th.t0, meta)


def fit_length(data: np.ndarray, n_samples: int) -> np.ndarray:
    """``data`` (channels, m) cut or padded with its last value to ``n_samples``.  The rig plays
    up to the drive's last sample, so its record at the drive's rate may be one sample short."""
    data = data[:, :n_samples]
    if data.shape[1] < n_samples:
        data = np.hstack([data, np.repeat(data[:, -1:], n_samples - data.shape[1], axis=1)])
    return data


class StreamResampler:
    """:func:`resample_history`'s resampling fed block by block, at memory bounded by the block.

    The input is fed in blocks (:meth:`feed`, shape (n_channels, m), any m); :meth:`finish`
    returns the whole output at the new rate, equal to ``resample_poly(x, up, down, window=
    ("kaiser", 8), padtype="line")`` of the whole input (bit-identical in the tests: each output
    sample is computed by the same polyphase sum over the same input samples).  Internally the
    input is cut into pieces starting on multiples of ``down`` samples (so that the output
    phases are those of the whole record), each resampled with :attr:`context` input samples
    each side, far beyond the filter's half length (10 ``down`` / ``up`` input samples), and
    only its middle is kept.  The record's two ends are padded as ``padtype="line"`` pads the
    whole record (the line through its first and last samples), so the first piece waits for
    the last sample.  Only the output (at the new rate) and a few pieces of input are held.
    """

    def __init__(self, fs_in: float, fs_out: float, n_channels: int, *, piece: int = 50):
        self.up, self.down = _rational_factor(fs_in, fs_out)
        half = 10 * max(self.up, self.down) / self.up            # filter half length, input samples
        self.context = self.down * int(np.ceil((2 * half + 8) / self.down))
        self.piece = self.down * max(1, int(piece))               # input samples per piece
        self.n_channels = int(n_channels)
        self._buf: list[np.ndarray] = []      # input from self._buf_start on
        self._buf_n = 0
        self._buf_start = 0
        self._done = 0                        # input samples whose outputs are in self._out
        self._head: np.ndarray | None = None  # the first pieces, resampled at finish
        self._out: list[np.ndarray] = []
        self._n = 0

    def _resample(self, x: np.ndarray) -> np.ndarray:
        return _resample_poly(x, self.up, self.down)

    def _take(self, a: int, b: int) -> np.ndarray:
        """Input samples [a, b) from the buffer."""
        x = np.hstack(self._buf) if len(self._buf) > 1 else self._buf[0]
        self._buf = [x]
        return x[:, a - self._buf_start:b - self._buf_start]

    def feed(self, block: np.ndarray) -> None:
        block = np.asarray(block, float)
        self._buf.append(block)
        self._buf_n += block.shape[1]
        self._n += block.shape[1]
        c, p = self.context, self.piece
        if self._head is None:
            if self._n < 2 * c + p:
                return
            self._head = self._take(0, c + c).copy()      # outputs of [0, c) wait for the end
            self._done = c
        while self._n - self._done >= p + c:                # [done, done+p) has its context
            a, b = self._done, self._done + p
            y = self._resample(self._take(a - c, b + c))
            k0 = c * self.up // self.down
            self._out.append(y[:, k0:k0 + p * self.up // self.down])
            self._done = b
            drop = self._done - c - self._buf_start        # keep the context before done
            if drop > 0:
                x = self._take(self._buf_start + drop, self._buf_start + self._buf_n)
                self._buf, self._buf_start, self._buf_n = [x.copy()], self._buf_start + drop, x.shape[1]

    def finish(self) -> np.ndarray:
        """The whole output, shape (n_channels, ceil(n_in * up / down))."""
        n, c = self._n, self.context
        if self._head is None:                               # short: one piece, as resample_poly
            x = np.hstack(self._buf) if self._buf else np.zeros((self.n_channels, 0))
            return self._resample(x)
        x = self._take(self._done - c, n)
        first, last = self._head[:, :1], x[:, -1:]
        slope = (last - first) / (n - 1)
        # the padding resample_poly(padtype="line") gives the whole record, made explicit
        left = first + slope * np.arange(-c, 0)
        right = last + slope * np.arange(1, c + 1)
        k0 = c * self.up // self.down
        head = self._resample(np.hstack([left, self._head]))[:, k0:k0 + c * self.up // self.down]
        tail = self._resample(np.hstack([x, right]))
        n_out = -(-n * self.up // self.down)
        tail = tail[:, k0:k0 + n_out - (self._done * self.up // self.down)]
        return np.hstack([head] + self._out + [tail])
