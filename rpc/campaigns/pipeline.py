"""One point of a campaign: target -> identification -> iteration -> figures of merit.

:func:`run_point` is the pipeline that ``rpc compare``, ``rpc study`` and any later campaign
call: it identifies the rig once on a target (multisine BLA, the excitation shaped by the
target's wheel inputs when it has them), iterates the drives with each requested law on that
FRF, and computes every figure of merit in one place (:func:`outer_loop_figures`), so that each
metric has one definition:

- ``iterations_to_5pct`` / ``iterations_to_2pct``: first iteration (u0 is 1) whose worst-channel
  rms error is at or below the tolerance;
- ``contraction``, ``contraction_per_iteration``, ``floor_pct``, ``floor_iteration``,
  ``floor_reached_at``, ``stalled`` (:func:`run_metrics`);
- ``final_error_pct`` (and ``final_error_pct_per_channel``): the error of the drive the run
  returned: classic, the last drive; improved, its accepted drive of least error, never a
  rejected one (:func:`rpc.iteration._step.result_iteration`);
- ``max_current_ma``: the largest valve current of any drive played;
- ``drive_vs_road``: how close the returned drive comes to the road under the wheels
  (:func:`drive_vs_road`), when the target carries its wheel inputs.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Mapping, Sequence

import numpy as np

from plant.channels import CORNERS
from plant.errors import ToolkitError, one_line

if TYPE_CHECKING:
    from innerloop import Rig

    from ..identify import RigIdentification
    from ..iteration import IterationResult, IterationSettings
    from ..targets import Target

__all__ = ["PointError", "PointRun", "PointResult", "run_point", "outer_loop_figures",
           "returned_entry", "run_metrics", "iterations_to", "band_limit", "drive_vs_road",
           "TOLERANCES", "FLOOR_MARGIN", "STALL_RATIO"]

TOLERANCES = (5.0, 2.0)        # % rms error the counts are reported for
FLOOR_MARGIN = 1.1             # "at the floor": within 10 % of the lowest error reached
STALL_RATIO = 0.9              # a last contraction above this: the error has stalled

Progress = Callable[[str], None]


class PointError(ToolkitError, RuntimeError):
    """A stage of a point (identification, iteration) failed; the message names the stage."""

    def __init__(self, stage: str, cause: BaseException):
        self.stage = stage
        self.cause = cause
        super().__init__(f"{stage}: {one_line(cause)}")


# -- figures of merit (pure functions of a run's numbers) --------------------------------------
def iterations_to(worst: Sequence[float], tol: float) -> int | None:
    """First iteration (1-based; u0 is 1) whose worst-channel error is <= ``tol``; None if none."""
    for k, e in enumerate(worst, 1):
        if e <= tol:
            return k
    return None


def run_metrics(history: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Counts, contraction and floor from an :class:`~rpc.iteration.IterationResult` history.

    ``contraction_per_iteration[k-1]`` = worst error of iteration k+1 / that of iteration k.
    The floor is the lowest worst-channel error; the floor is "reached" at the first iteration
    within ``FLOOR_MARGIN`` of it, and ``contraction`` is the geometric mean of the ratios up to
    that iteration: (e_reach / e_1)^(1 / (reach - 1)).  ``stalled``: the last ratio is above
    ``STALL_RATIO`` (the error no longer falls); otherwise the run stopped (tolerance or max-iter)
    while still falling and the floor is an upper bound.
    """
    worst = [float(h["max_error_pct"]) for h in history]
    ratios = [worst[k + 1] / worst[k] for k in range(len(worst) - 1) if worst[k] > 0]
    out: dict[str, Any] = {
        "iterations_played": len(worst),
        "worst_error_pct": worst,
        "error_pct": [dict(h["error_pct"]) for h in history],
        "accepted": [bool(h.get("accepted", True)) for h in history],
        "contraction_per_iteration": ratios,
    }
    if any(h.get("predicted_error_pct") for h in history):
        # the law's model's prediction of each drive's error (improved law; None where none)
        out["predicted_error_pct"] = [None if not h.get("predicted_error_pct") else
                                      dict(h["predicted_error_pct"]) for h in history]
        out["line_gain_next"] = [h.get("line_gain_next") for h in history]
        out["model_next"] = [h.get("model_next") for h in history]
    for tol in TOLERANCES:
        out[f"iterations_to_{tol:g}pct"] = iterations_to(worst, tol)
    if not worst:
        out.update(floor_pct=None, floor_iteration=None, floor_reached_at=None, contraction=None,
                   stalled=None)
        return out
    floor = min(worst)
    reach = next(k for k, e in enumerate(worst, 1) if e <= FLOOR_MARGIN * floor)
    out["floor_pct"] = floor
    out["floor_iteration"] = worst.index(floor) + 1
    out["floor_reached_at"] = reach
    out["contraction"] = (worst[reach - 1] / worst[0]) ** (1.0 / (reach - 1)) if reach > 1 else None
    out["stalled"] = bool(ratios and ratios[-1] > STALL_RATIO)
    return out


def band_limit(x: np.ndarray, fs: float, band: tuple[float, float]) -> np.ndarray:
    """Brick-wall band limit on the record's FFT (as the iteration does)."""
    n = x.shape[-1]
    X = np.fft.rfft(x, axis=-1)
    f = np.fft.rfftfreq(n, 1 / fs)
    X[..., (f < band[0]) | (f > band[1])] = 0
    return np.fft.irfft(X, n=n, axis=-1)


def drive_vs_road(drive: np.ndarray, road: np.ndarray, fs: float,
                  band: tuple[float, float], trim_s: float = 0.0) -> dict[str, Any]:
    """rms of (drive - wheel input) band-limited to ``band``, per corner: mm and % of the road's
    band rms; ``trim_s`` leaves out that much at each end after band-limiting (the drive is one
    period of an FFT, the road is not periodic: the ends differ most)."""
    n = min(drive.shape[1], road.shape[1])
    d = band_limit(drive[:, :n], fs, band)
    r = band_limit(road[:, :n], fs, band)
    m = int(round(trim_s * fs))
    if m > 0 and n > 4 * m:
        d, r = d[:, m:n - m], r[:, m:n - m]
    diff = np.sqrt(np.mean((d - r) ** 2, axis=1))
    rr = np.sqrt(np.mean(r ** 2, axis=1))
    return {"rms_diff_mm": {c: float(v * 1e3) for c, v in zip(CORNERS, diff)},
            "road_rms_mm": {c: float(v * 1e3) for c, v in zip(CORNERS, rr)},
            "rms_diff_pct": {c: float(100 * a / max(b, 1e-300)) for c, a, b in zip(CORNERS, diff, rr)}}


def returned_entry(result: "IterationResult") -> Mapping[str, Any] | None:
    """The history entry of the drive a run returned (None if none;
    :func:`rpc.iteration._step.result_iteration`)."""
    from ..iteration._step import result_iteration

    it = result_iteration(result.records, result.method) if result.records else None
    return None if it is None else result.history[it - 1]


def outer_loop_figures(result: "IterationResult") -> dict[str, Any]:
    """Every figure of merit of one iteration run (see the module doc), JSON-ready.

    Parameters
    ----------
    result : rpc.iteration.IterationResult
        A finished (or stopped) run of :func:`rpc.iteration.iterate`.

    Returns
    -------
    dict
        :func:`run_metrics` of its history (iterations played, worst and per-channel errors,
        ``iterations_to_5pct`` / ``iterations_to_2pct``, contraction, floor, stalled; the
        improved law's predictions), and of the drive the run *returned* (the last accepted one):
        ``final_error_pct`` and per channel, ``final_trac_worst`` and per channel; the run's
        ``taper_s`` and ``error_window_s``; ``max_current_ma``, the largest valve current played.
        None where the run has no such number.

    Examples
    --------
    >>> from rpc import iterate, outer_loop_figures
    >>> result = iterate(target.responses, controller="nlc", frf=ident.frf)   # doctest: +SKIP
    >>> fig = outer_loop_figures(result)                                      # doctest: +SKIP
    >>> fig["iterations_to_2pct"], fig["final_error_pct"]                     # doctest: +SKIP
    (5, 1.7...)
    """
    out = run_metrics(result.history)
    final = returned_entry(result)
    out["final_error_pct"] = None if final is None else float(final["max_error_pct"])
    out["final_error_pct_per_channel"] = None if final is None else dict(final["error_pct"])
    tr = None if final is None else final.get("trac")
    out["final_trac_worst"] = None if not tr else float(min(tr.values()))
    out["final_trac_per_channel"] = None if not tr else dict(tr)
    out["taper_s"] = result.meta.get("taper_s")
    out["error_window_s"] = result.meta.get("error_window_s")
    cur = [h.get("max_current_a") for h in result.history if h.get("max_current_a") is not None]
    out["max_current_ma"] = 1e3 * float(np.max(cur)) if cur else None
    return out


# -- the pipeline --------------------------------------------------------------------------------
@dataclass(frozen=True)
class PointRun:
    """One law's iteration at a point: the run, its figures, where it was saved."""

    method: str
    result: "IterationResult"
    figures: dict[str, Any]
    drive_vs_road: dict[str, Any] | None
    drive_vs_road_above_2hz: dict[str, Any] | None
    drive_vs_road_inner: dict[str, Any] | None
    run_file: Path | None
    run_time_s: float
    pairs: Any = None          # rpc.campaigns.frf_quality.PlayedPairs when run_point(keep_pairs=True)


@dataclass(frozen=True)
class PointResult:
    """A point: its identification and one :class:`PointRun` per law (what :func:`run_point`
    returns; frozen).

    Attributes
    ----------
    identification : rpc.identify.RigIdentification
        The rig identified once on the target (its ``frf`` is the one every law iterated with).
    frf_file : Path or None
        Where the FRF was written (``run_point(frf_file=...)``), None if not written.
    identify_time_s : float
        Wall-clock seconds of the identification.
    runs : list of PointRun
        One per law, in the order of ``methods``: the :class:`rpc.iteration.IterationResult`,
        its figures of merit (:func:`outer_loop_figures`), the drive against the road, the run
        file and the run's wall-clock seconds.
    band : (float, float)
        The band (Hz) of the identification and the iteration.
    road : numpy.ndarray (4, n) or None
        The target's wheel inputs, when it has them at the iteration's rate.

    Examples
    --------
    >>> point = run_point(target, "nlc", IterationSettings(), methods=("classic", "improved"))  # doctest: +SKIP
    >>> {r.method: r.figures["iterations_to_2pct"] for r in point.runs}                         # doctest: +SKIP
    {'classic': 6, 'improved': 3}
    """

    identification: "RigIdentification"
    frf_file: Path | None
    identify_time_s: float
    runs: list[PointRun]
    band: tuple[float, float]
    road: np.ndarray | None = field(default=None, repr=False)   # (4, n) wheel inputs at the target's rate


def run_point(target: "Target", rig: "Rig | str", settings: "IterationSettings", *,
              methods: Sequence[str] = ("classic",),
              identification: Mapping[str, Any] | None = None,
              frf_file: str | Path | None = None,
              run_file: Callable[[str], str | Path] | None = None,
              progress: Progress | None = None, keep_pairs: bool = False) -> PointResult:
    """Identify the rig on ``target`` once and iterate it with every law in ``methods``.

    Parameters
    ----------
    target : Target
        Responses to reproduce; its wheel inputs (when present) shape the identification drive
        and measure the drive against the road.
    rig : "nlc", "pid" or an :class:`innerloop.Rig`
        The rig, as :func:`rpc.identify.identify_rig` and :func:`rpc.iteration.iterate` take it.
    settings : IterationSettings
        The iteration's validated settings (gain, tolerance, drives at most, band, channels);
        its ``method`` is replaced by each of ``methods`` in turn.  The identification uses
        the same band.
    methods : laws to iterate with ("classic", "improved"), each on the same FRF.
    identification : extra keywords of :func:`rpc.identify.identify_rig` (``duration``,
        ``n_realisations``, ``seed``; default seed 0).
    frf_file : where to write the FRF (HDF5, no plots), or None.
    run_file : method -> run file path (the iteration's state, written after each iteration), or
        None for no files.
    keep_pairs : keep every drive played and its responses (:class:`rpc.campaigns.frf_quality.PlayedPairs`,
        ``PointRun.pairs``) for an FRF estimated along the iteration; needs a ``Rig`` or a name.

    Returns
    -------
    PointResult
        The identification and one :class:`PointRun` per law (its run, figures of merit,
        drive against the road, run file).

    Raises
    ------
    PointError
        The identification or an iteration raised a toolkit error (the stage is named).

    Examples
    --------
    >>> from rpc import read_target, run_point
    >>> from rpc.iteration import IterationSettings
    >>> target = read_target("road_response.h5")                                  # doctest: +SKIP
    >>> point = run_point(target, "nlc", IterationSettings(max_iter=8),
    ...                   methods=("classic", "improved"))                        # doctest: +SKIP
    >>> [run.figures["final_error_pct"] for run in point.runs]                     # doctest: +SKIP
    [1.9..., 0.8...]
    """
    from dataclasses import replace

    from ..identify import identify_rig, write_identification
    from ..iteration import FS, iterate
    from ..targets import target_record

    say = progress or (lambda m: None)
    band = settings.band
    laws = [replace(settings, method=m) for m in methods]     # each checked by IterationSettings
    t0 = time.perf_counter()
    shaped = target if target.wheel_inputs is not None else None
    say("identifying the rig ...")
    try:
        ident = identify_rig(rig, target=shaped, excitation="multisine", band=band,
                             **{"seed": 0, **dict(identification or {})})
    except ToolkitError as exc:
        raise PointError("identification", exc) from exc
    t_ident = time.perf_counter() - t0
    frf_path = None
    if frf_file is not None:
        frf_path, _ = write_identification(ident, frf_file, force=True, plots=False)
    fs = FS                       # the iteration's rate: it brings every target to it
    road = None
    if target.wheel_inputs is not None and target.wheel_inputs.fs == fs:
        road = target.wheel_inputs.data
    runs = []
    for law in laws:
        method = law.method
        t1 = time.perf_counter()
        path = Path(run_file(method)) if run_file is not None else None
        pairs, sim, played = None, None, rig
        if keep_pairs:
            sim, pairs, played = _recording_simulator(rig, law)
        try:
            res = iterate(target.responses.with_meta(target=target_record(target)), law, controller=played,
                          frf=ident.frf, state_path=path, simulate=sim,
                          progress=lambda m, me=method: say(f"{me} {m}"))
        except ToolkitError as exc:
            raise PointError("iteration", exc) from exc
        dvr = dvr2 = dvri = None
        if res.drive is not None and road is not None:
            drv = res.test_part(res.drive).data      # the target's span, where the road is
            dvr = drive_vs_road(drv, road, fs, band)
            dvr2 = drive_vs_road(drv, road, fs, (max(2.0, band[0]), band[1]))
            dvri = drive_vs_road(drv, road, fs, band, trim_s=1.0)
        runs.append(PointRun(method=method, result=res, figures=outer_loop_figures(res),
                             drive_vs_road=dvr, drive_vs_road_above_2hz=dvr2, drive_vs_road_inner=dvri,
                             run_file=path, run_time_s=time.perf_counter() - t1, pairs=pairs))
    return PointResult(identification=ident, frf_file=frf_path, identify_time_s=t_ident, runs=runs,
                       band=band, road=road)


def _recording_simulator(rig: Any, settings: "IterationSettings"):
    """The rig's ``simulate`` (:func:`rpc.iteration.rig_simulator`) that also keeps each drive
    played and its responses (the iteration's channels) in a :class:`~rpc.campaigns.frf_quality.PlayedPairs`;
    returns it, the pairs and the Rig it plays."""
    from .frf_quality import PlayedPairs
    from ..iteration import rig_simulator
    from ..iteration._settings import response_channels

    chans = response_channels(settings.channels)
    # the plates too when the improved law may use its physical model (iterate decides)
    simulate, rig_obj = rig_simulator(rig, chans, plates=settings.method == "improved"
                                      and settings.specimen is not None)
    pairs = PlayedPairs()

    def recording(drive, **kwargs):       # abort= goes to the rig, as without the recording
        out = simulate(drive, **kwargs)
        pairs.add(drive.data, out.select(chans).data, drive.fs)
        return out

    recording.checks_abort = True         # iterate() then runs it as its own rig simulator

    return recording, pairs, rig_obj
