"""Fatigue-sensitive editing of a multi-channel target: cut what does no damage, on every channel
at once (docs/editing.md).

The method is a lab's (nCode GlyphWorks' and MTS RPC Pro's fatigue editing):

1. **Damage per window.**  Every counted channel is rainflow counted once
   (:func:`rpc.fatigue.rainflow_cycles`); a cycle of range ``S`` and count ``n`` does the
   pseudo-damage ``n S^m`` (Basquin exponent ``m`` per channel, default
   :data:`rpc.fatigue.DEFAULT_BASQUIN_EXPONENT`), and half of it is booked to the window of
   :data:`WINDOW_S` holding the reversal the cycle starts at, half to the window of the reversal
   it ends at: the two turning points that make the cycle (time-correlated damage).  A cycle
   kept needs its two reversals, not the quiet stretch between them, so its damage is not spread
   over the time it spans.
2. **The windows kept.**  Each channel's damage per window is divided by its total; the windows
   are ranked by the sum of these shares over the counted channels and the shortest run of the
   ranking holding the fraction ``q`` of every channel's damage is kept (:func:`kept_mask`):
   the same cuts on every channel, the wheel inputs included, so the record stays
   time-correlated.
3. **Segments.**  A kept run shorter than the minimum segment is widened to it, a cut shorter
   than the crossfade is kept (nothing to gain).  The record's first and last minimum segment
   are kept: the edited record starts and ends as the original does, so the lead-in and
   lead-out over which ``rpc iterate`` tapers the target to rest (holding its first and last
   sample) meet the same samples.  (Cut elsewhere, an end lands where the damage is, on a large
   acceleration held over the lead-out: the first drive of a 10-minute road's edit was refused,
   11 cm against the 10 cm stroke limit, in the lead-out.)
4. **Joins.**  Consecutive segments are crossfaded over ``crossfade_s`` in what is cut (each
   kept run of windows is widened into the cut by half the crossfade, and the crossfade is
   centred on that edge: the kept windows are copied whole) with the quintic smoothstep (:func:`crossfade_weight`; its first and second
   derivatives vanish at both ends), every channel alike, so the edited wheel inputs (road
   heights) have no step in position, velocity or acceleration, nor the responses in value,
   slope or curvature.  The edited record is exactly as long as the segments kept.  (An
   acceleration crossfaded so leaves its double integral a constant velocity offset per join,
   content at 0 Hz outside any control band; crossfading its displacement instead adds an
   acceleration transient at each join that moves one stretch's position to the next's, rougher
   than the road: tried, and not kept.)
5. **Measured, not estimated.**  The damage kept is the pseudo-damage of the edited record
   (:func:`rpc.fatigue.pseudo_damage`) over the original's, per channel: the joins re-pair
   cycles, and the widened segments add damage.  With a damage to keep, ``q`` is found by
   bisection (:data:`SEARCH_STEPS` edits measured, starting at ``q`` = the fraction asked): the
   shortest edit measured to keep enough on every counted channel (the whole record when none
   does).  With a length to reach, the largest ``q`` whose edit fits (by bisection; the damage
   kept is then measured and reported).

:func:`edit_target` returns the edited :class:`~rpc.targets.Target` (its metadata gains an
``edit`` record, :func:`edit_record`) and the record; :func:`write_edited_target` writes it.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from plant.errors import InputError
from plant.signals import TimeHistory

from .fatigue import DEFAULT_BASQUIN_EXPONENT, pseudo_damage, rainflow_cycles
from .targets import Target

__all__ = ["EditError", "edit_target", "edit_record", "write_edited_target", "plot_edit",
           "write_edit_plot", "crossfade_weight", "splice", "window_damage", "psd_change_pct",
           "kept_mask", "DEFAULT_KEEP_DAMAGE", "DEFAULT_MIN_SEGMENT_S", "DEFAULT_CROSSFADE_S",
           "WINDOW_S", "PSD_SEGMENT_S", "SEARCH_STEPS"]

#: The fraction of each counted channel's pseudo-damage kept when no length is asked: 95 %, the
#: figure labs commonly edit to (the damage lost, 5 %, is within the scatter of a road's damage
#: from one drive to the next).
DEFAULT_KEEP_DAMAGE = 0.95
#: The shortest segment kept (s): 1 s, several periods of the body's modes (1-2 Hz) and many of
#: the wheel hop (10-15 Hz), so that a kept event carries its response.
DEFAULT_MIN_SEGMENT_S = 1.0
#: The crossfade over each join (s): 0.25 s, a quarter of the minimum segment; long enough that
#: the smoothstep's jerk (60 x the level difference / crossfade^3 at its ends) stays within the
#: road's own (docs/editing.md gives the figures).
DEFAULT_CROSSFADE_S = 0.25
#: The time resolution of the cuts (s): damage is booked, and cuts are made, per window.
WINDOW_S = 0.25
#: Welch segment of the PSD change (s), with a Hann window: the iteration's PSD figures' too.
PSD_SEGMENT_S = 4.0
#: Bisection steps of the fraction ``q`` the cuts are made for, each edit measured (module doc).
SEARCH_STEPS = 8


class EditError(InputError):
    """An edit that cannot be made as asked (one line, naming the value)."""


# ---------------------------------------------------------------------------------------------
# the pieces
# ---------------------------------------------------------------------------------------------
def crossfade_weight(n: int) -> np.ndarray:
    """The weights (n,) of the incoming segment over a crossfade of ``n`` samples, rising from 0
    to 1: the quintic smoothstep ``w = 10 t^3 - 15 t^4 + 6 t^5`` at ``t = (j + 0.5) / n``, whose
    first and second derivatives vanish at t = 0 and 1 (C2: the crossfaded record has no step in
    value, slope or curvature); ``w[j] + w[n - 1 - j] = 1``."""
    t = (np.arange(n) + 0.5) / max(n, 1)
    return t ** 3 * (10 - 15 * t + 6 * t * t)


def splice(data: np.ndarray, segments: Sequence[tuple[int, int]], n_fade: int) -> np.ndarray:
    """The kept ``segments`` of ``data`` (channels, n) joined, each join crossfaded.

    Parameters
    ----------
    data : ndarray, shape (n_channels, n_samples)
    segments : sequence of (start, end) sample indices, end exclusive, increasing, disjoint
        Consecutive segments at least ``n_fade`` apart and internal ones at least ``n_fade`` long.
    n_fade : int
        Samples of each crossfade (even; 0: butt joins, a step at each).  The crossfade is
        centred on the cut point: the outgoing segment continues ``n_fade / 2`` samples past its
        end, the incoming starts ``n_fade / 2`` before its start, weighted by
        :func:`crossfade_weight`.

    Returns
    -------
    ndarray, shape (n_channels, sum of the segments' lengths)
    """
    data = np.asarray(data, float)
    h = n_fade // 2
    w = crossfade_weight(2 * h)
    parts = []
    last = len(segments) - 1
    for k, (s, e) in enumerate(segments):
        a = s + (h if k > 0 else 0)
        b = e - (h if k < last else 0)
        parts.append(data[:, a:b])
        if k < last and h:
            s2 = segments[k + 1][0]
            parts.append((1 - w) * data[:, e - h:e + h] + w * data[:, s2 - h:s2 + h])
    return np.concatenate(parts, axis=1) if parts else data[:, :0]


def window_damage(x: np.ndarray, m: float, window_n: int) -> np.ndarray:
    """Pseudo-damage per window of ``window_n`` samples of the 1-D signal ``x`` (n,), Basquin
    exponent ``m``: each rainflow cycle's ``n S^m`` half to the window of its first reversal,
    half to that of its last (:func:`rpc.fatigue.rainflow_cycles`).  Shape
    (ceil(n / window_n),); it sums to :func:`rpc.fatigue.pseudo_damage` of ``x``."""
    n_win = -(-len(x) // window_n)
    cyc = rainflow_cycles(x)
    if not len(cyc):
        return np.zeros(n_win)
    d = cyc[:, 1] * cyc[:, 0] ** m / 2
    return (np.bincount((cyc[:, 2] // window_n).astype(int), d, n_win)
            + np.bincount((cyc[:, 3] // window_n).astype(int), d, n_win))


def kept_mask(damage: np.ndarray, fraction: float, min_segment_w: int, min_gap_w: int, *,
              keep_ends: bool = True) -> np.ndarray:
    """The windows kept (W,) bool, for the fraction ``fraction`` of every channel's damage.

    ``damage`` (c, W) is each counted channel's damage per window; each row is divided by its
    total (a row without damage is left out), the windows are ranked by the sum of these shares
    over the channels, and the shortest run of the ranking that holds ``fraction`` of every
    channel's damage is kept.  Then every kept run is widened to ``min_segment_w`` windows
    (about its centre, within the record) and every cut between two runs shorter than
    ``min_gap_w`` windows is kept.  With ``keep_ends`` the first and the last ``min_segment_w``
    windows are kept too: the edited record starts and ends as the original does.  More windows
    for a larger ``fraction``, never fewer."""
    totals = damage.sum(axis=1)
    share = damage[totals > 0] / totals[totals > 0, None]
    n_win = damage.shape[1]
    keep = np.zeros(n_win, bool)
    if len(share):
        order = np.argsort(-share.sum(axis=0), kind="stable")
        reached = np.all(np.cumsum(share[:, order], axis=1) >= min(fraction, 1.0) * (1 - 1e-12), axis=0)
        k = int(np.argmax(reached)) + 1 if reached.any() else n_win
        keep[order[:k]] = True
    min_segment_w = min(min_segment_w, n_win)
    if keep_ends:
        keep[:min_segment_w] = True
        keep[n_win - min_segment_w:] = True
    for _ in range(n_win + 1):           # each pass widens or fills: ends when nothing changes
        before = keep.copy()
        for s, e in _runs(keep):
            if e - s < min_segment_w:
                s2 = max(0, s - (min_segment_w - (e - s)) // 2)
                e2 = min(n_win, s2 + min_segment_w)
                keep[e2 - min_segment_w:e2] = True
        runs = _runs(keep)
        for (_, e), (s, _) in zip(runs[:-1], runs[1:]):
            if s - e < min_gap_w:
                keep[e:s] = True
        if np.array_equal(before, keep):
            break
    return keep


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """The runs of True in ``mask`` as (start, end) indices, end exclusive."""
    d = np.diff(np.concatenate(([0], mask.astype(np.int8), [0])))
    return list(zip(np.flatnonzero(d == 1).tolist(), np.flatnonzero(d == -1).tolist()))


def psd_change_pct(original: np.ndarray, edited: np.ndarray, fs: float) -> np.ndarray:
    """The change of each channel's PSD (%), per row of ``original`` (c, n) and ``edited``
    (c, n'): the area of the absolute difference of their Welch PSDs (Hann,
    :data:`PSD_SEGMENT_S` segments, mean removed), ``integral |P_e - P_o| df``, as % of the
    original's area ``integral P_o df`` (its mean square), over 0 to fs/2.  0 for the same
    spectrum; a PSD raised by 10 % at every line gives 10 %.  Two records of the same random
    process differ by the estimates' scatter (a few % for minutes of record)."""
    from scipy.signal import welch

    nper = min(original.shape[-1], edited.shape[-1], int(PSD_SEGMENT_S * fs))
    _, po = welch(original, fs=fs, nperseg=nper, axis=-1)
    _, pe = welch(edited, fs=fs, nperseg=nper, axis=-1)
    den = np.sum(po, axis=-1)
    return 100 * np.sum(np.abs(pe - po), axis=-1) / np.where(den > 0, den, 1.0)


# ---------------------------------------------------------------------------------------------
# the edit
# ---------------------------------------------------------------------------------------------
def _exponent_map(exponents: float | Mapping[str, float] | None, channels: Sequence[str],
                  names: Sequence[str]) -> dict[str, float]:
    """Each counted channel's Basquin exponent: a number for all, or channel -> exponent
    (unnamed channels :data:`DEFAULT_BASQUIN_EXPONENT`); refused: unknown names, m <= 0."""
    if exponents is None:
        given: dict[str, float] = {}
        default = DEFAULT_BASQUIN_EXPONENT
    elif isinstance(exponents, Mapping):
        given = dict(exponents)
        default = float(given.pop("*", DEFAULT_BASQUIN_EXPONENT))
    else:
        given, default = {}, exponents
    unknown = [k for k in given if k not in names]
    if unknown:
        raise EditError(f"exponent for unknown channel(s) {', '.join(unknown)}; the target has "
                        f"{', '.join(names)}")
    out = {c: float(given.get(c, default)) for c in channels}
    for c, m in out.items():
        if not (math.isfinite(m) and m > 0):
            raise EditError(f"Basquin exponent {m:g} for {c}: must be > 0 and finite")
    return out


def _check(target: Target, keep_damage: float, length: float | None, min_segment_s: float,
           crossfade_s: float, channels: Sequence[str] | None) -> tuple[str, ...]:
    r = target.responses
    if channels is None:
        chans = tuple(r.names)
    else:
        chans = tuple(channels)
        unknown = [c for c in chans if c not in r.names]
        if unknown:
            raise EditError(f"unknown channel(s) {', '.join(unknown)}; the target has {', '.join(r.names)}")
        if not chans:
            raise EditError("no channel to count: give at least one")
    if length is None and not (0 < keep_damage <= 1):
        raise EditError(f"damage to keep {100 * keep_damage:g} %: must be in (0, 100] %")
    if not (math.isfinite(min_segment_s) and min_segment_s > 0):
        raise EditError(f"minimum segment {min_segment_s:g} s: must be > 0")
    if not (math.isfinite(crossfade_s) and crossfade_s >= 0):
        raise EditError(f"crossfade {crossfade_s:g} s: must be >= 0")
    if crossfade_s > min_segment_s:
        raise EditError(f"crossfade {crossfade_s:g} s is longer than the minimum segment "
                        f"{min_segment_s:g} s: a segment would be all crossfade")
    dur = r.duration
    if dur <= min_segment_s:
        raise EditError(f"the record is {dur:.6g} s long, no longer than the minimum segment "
                        f"{min_segment_s:g} s: nothing can be cut")
    if length is not None:
        if not (math.isfinite(length) and length > 0):
            raise EditError(f"length {length:g} s: must be > 0")
        if length >= dur:
            raise EditError(f"length {length:.6g} s is not shorter than the record ({dur:.6g} s): "
                            f"nothing to cut")
        if length < min_segment_s:
            raise EditError(f"length {length:.6g} s is shorter than the minimum segment "
                            f"{min_segment_s:g} s")
    data = np.asarray(r.data, float)
    if not np.all(np.isfinite(data)):
        bad = [n for n, row in zip(r.names, data) if not np.all(np.isfinite(row))]
        raise EditError(f"the target has NaN or infinite samples in {', '.join(bad)}")
    if target.wheel_inputs is not None and target.wheel_inputs.n_samples != r.n_samples:
        raise EditError(f"the wheel inputs ({target.wheel_inputs.n_samples} samples) and the "
                        f"responses ({r.n_samples}) differ in length: they cannot be cut alike")
    return chans


def edit_target(target: Target, *, keep_damage: float = DEFAULT_KEEP_DAMAGE, length: float | None = None,
                exponents: float | Mapping[str, float] | None = None,
                min_segment_s: float = DEFAULT_MIN_SEGMENT_S, channels: Sequence[str] | None = None,
                crossfade_s: float = DEFAULT_CROSSFADE_S) -> tuple[Target, dict[str, Any]]:
    """Cut from ``target`` what does no damage, the same cuts on every channel (module doc).

    Parameters
    ----------
    target : Target
        Responses (c, n) and, when it has them, wheel inputs (4, n), cut alike.
    keep_damage : float, keyword-only
        The fraction of the pseudo-damage to keep on every counted channel, in (0, 1]
        (default :data:`DEFAULT_KEEP_DAMAGE`); not used when ``length`` is given.
    length : float, optional, keyword-only
        The length to reach instead (s, shorter than the record): the damage kept is then the
        most one fraction for every channel gives within it (reported, not asked).
    exponents : float or mapping of channel name to float, optional, keyword-only
        Basquin exponent ``m`` (> 0): one for every channel, or per channel (key ``"*"`` the
        others'); default :data:`rpc.fatigue.DEFAULT_BASQUIN_EXPONENT`.
    min_segment_s : float, keyword-only
        The shortest segment kept, s (default :data:`DEFAULT_MIN_SEGMENT_S`).
    channels : sequence of str, optional, keyword-only
        The channels whose damage counts (default every response channel); all are cut.
    crossfade_s : float, keyword-only
        Each join's crossfade, s (default :data:`DEFAULT_CROSSFADE_S`; 0: butt joins, with a
        step at each; at most ``min_segment_s``).

    Returns
    -------
    edited : Target
        The edited responses and wheel inputs at the same rate, t0 = 0; ``meta`` the original's
        with ``edit`` the record; ``path`` None.
    record : dict
        :func:`edit_record`'s figures: compression, damage kept, rms and PSD change per
        channel, the kept segments (s of the original record), the settings.

    Raises
    ------
    EditError
        A fraction outside (0, 1], a length not shorter than the record or shorter than a
        segment, an unknown channel, an exponent <= 0, a record no longer than the minimum
        segment, non-finite samples (one line, naming the value).
    """
    chans = _check(target, keep_damage, length, min_segment_s, crossfade_s, channels)
    r = target.responses
    fs, n = r.fs, r.n_samples
    m_of = _exponent_map(exponents, chans, r.names)
    win_n = max(1, int(round(min(WINDOW_S, min_segment_s) * fs)))
    n_fade = 2 * int(round(crossfade_s * fs / 2))
    min_seg_w = max(1, int(math.ceil(min_segment_s * fs / win_n - 1e-9)))
    min_gap_w = max(1, int(math.ceil(n_fade / win_n - 1e-9)))
    data = np.asarray(r.data, float)
    idx = [r.names.index(c) for c in chans]
    D = np.array([window_damage(data[i], m_of[c], win_n) for c, i in zip(chans, idx)])
    total = np.array([pseudo_damage(data[i], m_of[c]) for c, i in zip(chans, idx)])

    h = n_fade // 2

    def segments_of(q: float) -> list[tuple[int, int]]:
        """The segments spliced: the kept runs of windows, each widened into the cuts by half a
        crossfade (the crossfade lies in what is cut; the kept windows are copied whole)."""
        runs = _runs(kept_mask(D, q, min_seg_w, min_gap_w))
        last = len(runs) - 1
        return [(s * win_n - (h if k > 0 else 0), min(e * win_n + (h if k < last else 0), n))
                for k, (s, e) in enumerate(runs)]

    measured: dict[tuple, bool] = {}

    def enough(segs: list[tuple[int, int]]) -> bool:
        """Every counted channel keeps ``keep_damage`` of its damage in the spliced record."""
        key = tuple(segs)
        if key not in measured:
            ed = splice(data[idx], segs, n_fade)
            d = np.array([pseudo_damage(row, m_of[c]) for c, row in zip(chans, ed)])
            measured[key] = bool(np.all(d >= keep_damage * total * (1 - 1e-9)))
        return measured[key]

    def size(segs: list[tuple[int, int]]) -> int:
        return sum(e - s for s, e in segs)

    whole = [(0, n)]
    segs = whole
    passes = 0
    if length is None:      # the shortest edit whose measured damage is enough on every channel
        lo, hi, q = 0.0, 1.0, float(keep_damage)
        for passes in range(1, SEARCH_STEPS + 1):
            trial = segments_of(q)
            if size(trial) >= n or enough(trial):
                hi = q
                if size(trial) < size(segs):
                    segs = trial
            else:
                lo = q
            q = 0.5 * (lo + hi)
    else:                   # the largest fraction whose edit fits in the length
        target_n = int(round(length * fs))
        segs = segments_of(0.0)
        if size(segs) > target_n:
            raise EditError(f"length {length:.6g} s: the shortest edit of segments of at least "
                            f"{min_segment_s:g} s is {size(segs) / fs:.6g} s")
        lo, hi = 0.0, 1.0
        for passes in range(1, 31):
            mid = 0.5 * (lo + hi)
            trial = segments_of(mid)
            if size(trial) <= target_n:
                lo, segs = mid, trial
            else:
                hi = mid
    if not segs:
        segs = whole
    edited_r = TimeHistory(splice(data, segs, n_fade), fs, r.names, r.units, 0.0, dict(r.meta))
    wi = target.wheel_inputs
    edited_w = None if wi is None else TimeHistory(splice(wi.data, segs, n_fade), wi.fs, wi.names,
                                                   wi.units, 0.0, dict(wi.meta))
    record = edit_record(target, edited_r, segs, chans=chans, exponents=m_of,
                         keep_damage=None if length is not None else keep_damage, length=length,
                         min_segment_s=min_segment_s, crossfade_s=n_fade / fs, window_s=win_n / fs,
                         passes=passes)
    meta = {**dict(target.meta), "edit": record}
    return Target(edited_r, edited_w, meta, None), record


def edit_record(target: Target, edited: TimeHistory, segments: Sequence[tuple[int, int]], *,
                chans: Sequence[str], exponents: Mapping[str, float], keep_damage: float | None,
                length: float | None, min_segment_s: float, crossfade_s: float, window_s: float,
                passes: int) -> dict[str, Any]:
    """The ``edit`` record (JSON values): the source, the settings, ``compression`` (edited /
    original length), ``damage_kept`` (edited / original pseudo-damage per response channel,
    with the channel's exponent; None for a channel without cycles), ``rms_change_pct`` and
    ``psd_change_pct`` (:func:`psd_change_pct`) per response channel, ``segments_s`` (the kept
    segments, [start, end] in s of the original record) and the worst counted channel."""
    from plant.parameters import file_hash

    r = target.responses
    fs = r.fs
    o, e = np.asarray(r.data, float), np.asarray(edited.data, float)
    damage_kept: dict[str, float | None] = {}
    for name, xo, xe in zip(r.names, o, e):
        m = exponents.get(name, DEFAULT_BASQUIN_EXPONENT)
        d0 = pseudo_damage(xo, m)
        damage_kept[name] = float(pseudo_damage(xe, m) / d0) if d0 > 0 else None
    rms_o = np.sqrt(np.mean((o - o.mean(axis=1, keepdims=True)) ** 2, axis=1))
    rms_e = np.sqrt(np.mean((e - e.mean(axis=1, keepdims=True)) ** 2, axis=1))
    rms = 100 * (rms_e - rms_o) / np.where(rms_o > 0, rms_o, 1.0)
    psd = psd_change_pct(o - o.mean(axis=1, keepdims=True), e - e.mean(axis=1, keepdims=True), fs)
    counted = [c for c in chans if damage_kept[c] is not None]
    worst = min(counted, key=lambda c: damage_kept[c]) if counted else None
    src = target.path
    return {
        "method": "fatigue-sensitive editing: rainflow pseudo-damage booked to the windows of each "
                  "cycle's two reversals; the windows holding the damage on every counted channel "
                  "kept; the same cuts on every channel; joins crossfaded (quintic smoothstep, C2)",
        "source": {"file": None if src is None else str(src),
                   "sha256": file_hash(src) if src is not None and Path(src).is_file() else None,
                   "duration_s": r.duration, "n_samples": r.n_samples},
        "fs_hz": fs,
        "keep_damage": keep_damage, "length_s": length,
        "channels": list(chans), "exponents": {c: float(exponents[c]) for c in chans},
        "window_s": window_s, "min_segment_s": min_segment_s, "crossfade_s": crossfade_s,
        "crossfade": "quintic smoothstep (C2)" if crossfade_s > 0 else "none (butt joins)",
        "search_steps": passes,
        "duration_s": edited.duration, "compression": edited.duration / r.duration,
        "damage_kept": damage_kept,
        "worst_channel": worst, "worst_damage_kept": None if worst is None else damage_kept[worst],
        "rms_change_pct": {nm: float(v) for nm, v in zip(r.names, rms)},
        "psd_change_pct": {nm: float(v) for nm, v in zip(r.names, psd)},
        "n_segments": len(segments),
        "segments_s": [[s / fs, e_ / fs] for s, e_ in segments],
        "wheel_inputs": target.wheel_inputs is not None,
    }


# ---------------------------------------------------------------------------------------------
# files and figures
# ---------------------------------------------------------------------------------------------
def write_edited_target(path: str | os.PathLike, edited: Target, *, force: bool = False) -> Path:
    """Write ``edited`` by the suffix of ``path``: HDF5 (``.h5``, ``.hdf5``) the target file
    (responses, wheel inputs when it has them, metadata with the ``edit`` record), RPC III or CSV
    its responses only (atomically; an existing file only with ``force``)."""
    from .io import FORMAT_BY_EXTENSION, write_signals, write_timehistory_any

    p = Path(path)
    if FORMAT_BY_EXTENSION.get(p.suffix.lower()) == "hdf5":
        groups = {"responses": edited.responses}
        if edited.wheel_inputs is not None:
            groups["wheel_inputs"] = edited.wheel_inputs
        return write_signals(p, groups, meta=edited.meta, force=force)
    return write_timehistory_any(p, edited.responses, force=force)


def plot_edit(target: Target, record: Mapping[str, Any], channel: str | None = None, *, fig=None):
    """What was cut: ``channel`` of the original ``target`` (default the record's first counted
    channel) against time with the cut parts shaded, its cumulative pseudo-damage (% of its
    total) with the same shading, and the damage kept per channel (%) beside the length kept.
    Returns the matplotlib figure (a new one unless ``fig`` is given)."""
    import matplotlib
    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    r = target.responses
    ch = channel or record["channels"][0]
    x = np.asarray(r.data[r.names.index(ch)], float)
    t = np.arange(r.n_samples) / r.fs
    m = record["exponents"].get(ch, DEFAULT_BASQUIN_EXPONENT)
    win_n = max(1, int(round(record["window_s"] * r.fs)))
    dw = window_damage(x, m, win_n)
    tw = np.minimum(np.arange(1, len(dw) + 1) * win_n, r.n_samples) / r.fs
    cum = 100 * np.cumsum(dw) / max(dw.sum(), np.finfo(float).tiny)
    if fig is None:
        fig = plt.figure(figsize=(11, 8))
    ax1, ax2, ax3 = fig.subplots(3, 1, gridspec_kw={"height_ratios": [2, 1.3, 1.3]})
    segs = record["segments_s"]
    cuts = [(a, b) for a, b in zip([0.0] + [e for _, e in segs], [s for s, _ in segs] + [r.duration]) if b > a]
    ax1.plot(t, x, lw=0.4, color="C0")
    ax2.step(tw, cum, where="post", color="C1")
    for ax in (ax1, ax2):
        for a, b in cuts:
            ax.axvspan(a, b, color="0.8", lw=0)
        ax.set_xlim(0, r.duration)
    ax1.set_ylabel(f"{ch} ({r.unit(ch)})")
    ax1.set_title(f"{target.name}: {100 * record['compression']:.1f} % of the length kept in "
                  f"{record['n_segments']} segments (cut parts shaded)")
    ax2.set_ylabel(f"cumulative damage, m={m:g} (%)")
    ax2.set_xlabel("time in the original record (s)")
    names = list(record["damage_kept"])
    vals = [100 * (record["damage_kept"][nm] or 0) for nm in names]
    colors = ["C0" if nm in record["channels"] else "0.6" for nm in names]
    ax3.bar(range(len(names)), vals, color=colors)
    ax3.axhline(100 * record["compression"], color="C3", ls="--", lw=1,
                label=f"length kept {100 * record['compression']:.1f} %")
    if record.get("keep_damage"):
        ax3.axhline(100 * record["keep_damage"], color="k", ls=":", lw=1,
                    label=f"damage asked {100 * record['keep_damage']:g} %")
    ax3.set_xticks(range(len(names)))
    ax3.set_xticklabels([nm.replace("_acc", "") for nm in names], rotation=30, ha="right", fontsize=8)
    ax3.set_ylabel("damage kept (%)")
    ax3.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    return fig



def write_edit_plot(path: str | os.PathLike, target: Target, record: Mapping[str, Any],
                    channel: str | None = None, *, force: bool = False) -> Path:
    """:func:`plot_edit` saved as a PNG at ``path`` (atomically; an existing file only with
    ``force``)."""
    import matplotlib.pyplot as plt

    from .io._atomic import atomic_output

    fig = plot_edit(target, record, channel)
    try:
        with atomic_output(path, force=force) as tmp:
            fig.savefig(tmp, dpi=90, format="png")
    finally:
        plt.close(fig)
    return Path(path)
