"""Any rig: the offline loop of files a lab runs with its own controller (issue 13).

The toolkit writes a drive file, the lab's rig controller plays it and records a response file,
the toolkit reads that and writes the next drive.  Three pieces:

- :func:`play_drive` plays a drive on the simulated rig and returns every measured response
  channel (the ``rpc play`` command: the stand-in for the lab in tests and demonstrations, and a
  check of a drive before a lab run);
- :func:`identify_external` writes the identification drive ``DIR/excitation.drv`` (its design
  in the RPC III header), and once ``DIR/excitation_response.{rsp,h5,csv}`` exists estimates the
  FRF from the pair with :func:`rpc.identify.identify_from_records`;
- :func:`iterate_external` runs one call of the drive iteration: it writes ``DIR/drive_NNN.drv``
  and waits for ``DIR/response_NNN.{rsp,h5,csv}``; the next call reads that response and makes
  the next drive, with the same law objects and the same step
  (:func:`rpc.iteration._step.measure_step`) as the simulated loop.  The state (the law's state,
  the history, the next drive, the pending drive number and every file played and received with
  its SHA-256) lives in the run file.

Every refusal raises :class:`ExternalError` (one line in the ``rpc`` group) before anything is
written, so the run file stays as it was.  See docs/lab.md.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field, replace
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from plant.channels import PLATE_CHANNELS, SPINDLE_CHANNELS, drive_channels
from plant.errors import ToolkitError
from plant.imperfections import DEFAULT_RIG
from plant.parameters import default_actuator, file_hash
from plant.signals import TimeHistory, resample_history

__all__ = ["ExternalError", "ExternalExistsError", "RIGS", "RESPONSE_SUFFIXES", "EXCITATION_DRIVE",
           "EXCITATION_RESPONSE", "play_drive", "find_response", "read_response",
           "write_identification_drive", "excitation_design", "identify_external",
           "ExternalIdentification", "ExternalStep", "iterate_external", "drive_name",
           "response_stem"]

RIGS = ("ideal", "realistic")     # data/realistic.toml (docs/realistic.md)
RESPONSE_SUFFIXES = (".rsp", ".h5", ".csv")
EXCITATION_DRIVE = "excitation.drv"
EXCITATION_RESPONSE = "excitation_response"
FINAL_DRIVE = "drive_final.drv"
_RESPONSE_RE = re.compile(r"^response_(\d{3,})\.(rsp|h5|csv)$", re.IGNORECASE)

Progress = Callable[[str], None]


class ExternalError(ToolkitError, ValueError):
    """A response file or a folder the external workflow refuses (one line)."""


class ExternalExistsError(ToolkitError, FileExistsError):
    """The folder already holds the files a fresh external run would write."""


def _utc() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


def drive_name(k: int) -> str:
    return f"drive_{k:03d}.drv"


def response_stem(k: int) -> str:
    return f"response_{k:03d}"


def safety_name(k: int) -> str:
    """The sidecar beside drive ``k``: its abort levels and predicted peaks (JSON)."""
    return f"drive_{k:03d}.safety.json"


def _alternatives(directory: Path, stem: str) -> str:
    return f"{directory / stem}.rsp (or .h5/.csv)"


# -- playing a drive on the simulated rig --------------------------------------------------------
def play_drive(drive: TimeHistory, *, controller: str = "nlc", rig: str = DEFAULT_RIG,
               seed: int | None = None, check_limits: bool = True,
               abort: Any = None) -> tuple[TimeHistory, dict[str, Any]]:
    """Play ``drive`` (the four ``drive_*_pos`` channels, m) on the simulated rig and return every
    measured response channel of a road target (names and units of
    :data:`rpc.targets.TARGET_CHANNELS`) and the four load-plate positions
    (:data:`plant.channels.PLATE_CHANNELS`) at the drive's rate and length, and a summary (limits,
    valve current).  ``rig``: only ``"ideal"`` today (the model as identified, deterministic);
    ``seed`` is recorded.  A drive over the limits (:func:`rpc.iteration.check_drive`) is refused
    unless ``check_limits=False``.  ``abort`` (:class:`innerloop.AbortLevels`): the rig watches
    them; when one is left the response returned is the record up to it and the ramp-down to
    rest (longer or shorter than the drive) and ``info["aborted"]`` says channel, value, level
    and time."""
    from innerloop import Rig, make_rig, rig_controller

    from ..iteration import LIMITS, check_drive
    from ..targets import TARGET_CHANNELS

    recorded = tuple(TARGET_CHANNELS) + tuple(PLATE_CHANNELS)    # a lab records its plates' LVDTs too

    if rig not in RIGS:
        raise ExternalError(f"unknown rig {rig!r}; only {', '.join(RIGS)} exists today")
    names = drive_channels()
    missing = [n for n in names if n not in drive.names]
    if missing:
        raise ExternalError(f"the drive has no channel(s) {', '.join(missing)} (it has "
                            f"{', '.join(drive.names)})")
    d = drive.select(names)
    bad = [f"{n} in {u!r}" for n, u in zip(d.names, d.units) if u.strip() != "m"]
    if bad:
        raise ExternalError(f"drive channels must be in m: {', '.join(bad)}")
    try:
        ctrl = rig_controller(controller, rig)       # the inner loop as this rig tunes it
    except ValueError as exc:
        raise ExternalError(str(exc)) from None
    r = Rig(ctrl) if rig == "ideal" else make_rig(ctrl, rig, seed=seed)
    chk = check_drive(d.data, d.fs, r.actuator.half_stroke, LIMITS)
    if check_limits and not chk["ok"]:
        raise ExternalError("drive over the limit, not played: " + "; ".join(chk["over"]))
    from innerloop import RigAbortError

    aborted = None
    try:
        res = r.simulate(d, abort=abort)
        out = res.responses(recorded, d.fs, d.n_samples)
    except RigAbortError as exc:           # the record up to the abort and the ramp-down, kept
        res, aborted = exc.partial, exc.record()
        out = res.responses(recorded, d.fs)
    imax = {c: float(np.max(np.abs(res.outputs[f"valve_{c}_current"]))) for c in ("FL", "FR", "RR", "RL")}
    info = {"controller": ctrl.name, "controller_description": ctrl.describe(), "rig": rig,
            "seed": seed, "fs": d.fs, "n_samples": d.n_samples, "duration_s": d.duration,
            "limits_ok": bool(chk["ok"]), "over": chk["over"],
            "peak_position_m": chk["peak_position_m"], "peak_velocity_mps": chk["peak_velocity_mps"],
            "peak_acceleration_mps2": chk["peak_acceleration_mps2"],
            "max_current_mA": {c: v * 1e3 for c, v in imax.items()},
            "rated_current_mA": r.actuator.rated_current * 1e3, "aborted": aborted}
    return out.with_meta(played_on=f"simulated rig ({rig}), {ctrl.describe()}", seed=seed), info


# -- response files ----------------------------------------------------------------------------
def find_response(directory: str | Path, stem: str) -> Path | None:
    """``DIR/stem.rsp``, ``.h5`` or ``.csv``, whichever exists (None if none); several is refused."""
    directory = Path(directory)
    found = [directory / (stem + s) for s in RESPONSE_SUFFIXES if (directory / (stem + s)).is_file()]
    if len(found) > 1:
        raise ExternalError(f"{directory}: several responses for one drive ({', '.join(p.name for p in found)}); "
                            "keep the one the rig recorded")
    return found[0] if found else None


def read_response(path: str | Path, *, channels: Sequence[str], fs: float, n_samples: int,
                  optional: Sequence[str] = ()) -> TimeHistory:
    """A recorded response, checked against the drive it answers: the ``channels`` present, the
    same length in time; another rate (>= 256 Hz, as for targets) is resampled to ``fs`` with the
    toolkit's anti-alias FIR.  Returns the chosen channels, and those of ``optional`` the file
    holds, at ``fs``, ``n_samples`` long."""
    from ..io import read_timehistory_any
    from ..iteration import MIN_FS

    path = Path(path)
    th = read_timehistory_any(path)           # a malformed file: FileFormatError naming it
    missing = [c for c in channels if c not in th.names]
    if missing:
        raise ExternalError(f"{path}: no channel(s) {', '.join(missing)} (it has {', '.join(th.names)})")
    th = th.select(tuple(channels) + tuple(c for c in optional if c in th.names and c not in channels))
    want_s = n_samples / fs
    if th.fs != fs:
        n_at = want_s * th.fs
        if th.fs < MIN_FS or abs(th.n_samples - n_at) > 0.5:
            raise ExternalError(f"{path}: sampled at {th.fs:g} Hz, {th.n_samples} samples "
                                f"({th.n_samples / th.fs:.3f} s); the drive is {n_samples} samples at "
                                f"{fs:g} Hz ({want_s:.3f} s)")
        th = resample_history(th, fs)
        if abs(th.n_samples - n_samples) > 1:
            raise ExternalError(f"{path}: {th.n_samples} samples after resampling to {fs:g} Hz, "
                                f"the drive has {n_samples}")
        data = th.data[:, :n_samples]
        if data.shape[1] < n_samples:
            data = np.hstack([data, data[:, -1:]])
        th = TimeHistory(data, fs, th.names, th.units, meta=th.meta)
    elif th.n_samples != n_samples:
        raise ExternalError(f"{path}: {th.n_samples} samples, the drive has {n_samples} "
                            f"({want_s:.3f} s at {fs:g} Hz)")
    return th


# -- identification ----------------------------------------------------------------------------
_LAYOUT_KEY = "RPCTK_EXCITATION_LAYOUT"


def write_identification_drive(directory: str | Path, *, excitation: str = "multisine",
                               band: tuple[float, float] = (0.5, 50.0), level: str | float = "auto",
                               target: Any = None, duration: float | None = None, seed: int = 0,
                               n_realisations: int = 4, n_periods: int = 2, n_transient: int = 1,
                               half_stroke: float | None = None, force: bool = False) -> tuple[Path, dict[str, Any]]:
    """Write ``DIR/excitation.drv``: the identification drive (multisine or random noise, faded
    in and out so that it starts and ends at rest), scaled within the drive limits (peak
    position, the identification's velocity limit, the iteration's command acceleration limit),
    its design in the RPC III header (``RPCTK_*`` keys).  Returns the path and the design."""
    from ..identify import (DEFAULT_FS, _make_excitation, check_drive_limits, plan_excitation)
    from ..io import write_timehistory_any
    from ..iteration import LIMITS, check_drive

    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    fs = DEFAULT_FS
    hs = default_actuator().half_stroke if half_stroke is None else float(half_stroke)
    plan = plan_excitation(band, level, target=target, fs=fs)
    ex = _make_excitation(excitation, plan, band, fs, seed,
                          duration=duration if excitation == "random" else None,
                          period=duration if excitation == "multisine" else None,
                          n_realisations=n_realisations, n_periods=n_periods, n_transient=n_transient)
    scale = check_drive_limits(ex.signal, hs)["scale"]
    acc = max(check_drive(ex.signal.data, fs, hs, LIMITS)["peak_acceleration_mps2"])
    scale = min(scale, LIMITS["acceleration_mps2"] / max(acc, 1e-300))
    drive = TimeHistory(ex.signal.data * scale, fs, ex.signal.names, ex.signal.units)
    chk = check_drive(drive.data, fs, hs, LIMITS)
    if not chk["ok"]:                 # cannot happen after scaling and the fade; belt and braces
        raise ExternalError("identification drive over the limit or not at rest: " + "; ".join(chk["over"]))
    header = {"RPCTK_EXCITATION": excitation, "RPCTK_BAND_HZ": f"{band[0]:g}-{band[1]:g}",
              "RPCTK_SEED": str(seed), "RPCTK_SCALE": repr(float(scale)),
              "RPCTK_LEVEL_RMS_M": ",".join(f"{v * scale:.6g}" for v in plan.rms),
              "RPCTK_LEVEL_SOURCE": plan.source.encode("cp1252", "replace").decode("cp1252")[:96]}
    if excitation == "multisine":
        d = ex.design
        k = np.asarray(d.lines)
        if not np.array_equal(k, np.arange(k[0], k[-1] + 1)):
            raise ExternalError("only contiguous multisine lines can be recorded in the drive file")
        header[_LAYOUT_KEY] = (f"N={d.n_period} M={d.n_realisations} E={d.n_experiments} "
                               f"P={d.n_periods} T={d.n_transient} tail={d.n_tail} "
                               f"scheme={d.scheme} lines={k[0]}-{k[-1]} fade={d.fade:g}")
    path = write_timehistory_any(directory / EXCITATION_DRIVE, drive, force=force, extra_header=header)
    return Path(path), {"header": header, "limits": chk, "scale": float(scale), "plan": plan}


def excitation_design(drive: TimeHistory, header: dict[str, str]):
    """The :class:`identification.MultisineDesign` of an identification drive file, rebuilt from
    its ``RPCTK_EXCITATION_LAYOUT`` header entry and its data (None for random excitation)."""
    from identification import MultisineDesign

    if header.get("RPCTK_EXCITATION", "").strip() == "random":
        return None
    text = header.get(_LAYOUT_KEY)
    if not text:
        raise ExternalError(f"the drive file has no {_LAYOUT_KEY} entry: not an identification drive "
                            "written by 'rpc identify --external'")
    try:
        kv = dict(item.split("=", 1) for item in text.split())
        N, M, E, P, T_, tail = (int(kv[x]) for x in ("N", "M", "E", "P", "T", "tail"))
        lo, hi = (int(v) for v in kv["lines"].split("-"))
        scheme, fade = kv["scheme"], float(kv["fade"])
    except (KeyError, ValueError):
        raise ExternalError(f"cannot read {_LAYOUT_KEY}={text!r}") from None
    n_in = drive.n_channels
    if scheme == "hadamard":
        from scipy.linalg import hadamard
        T = hadamard(n_in).astype(complex)
    elif scheme == "dft":
        i = np.arange(n_in)
        T = np.exp(-2j * np.pi * np.outer(i, i) / n_in)
    else:
        T = np.ones((n_in, E), complex)
    lines = np.arange(lo, hi + 1)
    design = MultisineDesign(fs=drive.fs, n_period=N, lines=lines, n_inputs=n_in, n_realisations=M,
                             n_experiments=E, n_periods=P, n_transient=T_, n_tail=tail, scheme=scheme,
                             T=T, spectra=np.zeros((M, n_in, E, lines.size), complex),
                             rms=np.sqrt(np.mean(drive.data ** 2, axis=1)), fade=fade,
                             seed=header.get("RPCTK_SEED"))
    if design.n_samples != drive.n_samples:
        raise ExternalError(f"the drive has {drive.n_samples} samples, its recorded design "
                            f"{design.n_samples}")
    # the designed line spectra, as played (mean over the measured periods)
    U = np.fft.rfft(design.split(drive.data), axis=-1)[..., lines] * (2.0 / N)   # (M, E, P, i, L)
    return replace(design, spectra=np.transpose(U.mean(axis=2), (0, 2, 1, 3)))


@dataclass(frozen=True)
class ExternalIdentification:
    """One call of :func:`identify_external`: waiting for ``record`` (``play`` to be played), or
    done with the identification ``result``; ``files`` the files played and received."""

    waiting: bool
    message: str
    play: Path
    record: str
    result: Any = None
    files: list[dict[str, Any]] = field(default_factory=list)


def identify_external(directory: str | Path, *, responses: Sequence[str] = SPINDLE_CHANNELS,
                      band: tuple[float, float] | None = None, estimator: str = "H1",
                      progress: Progress | None = None, **drive_options: Any) -> ExternalIdentification:
    """First call: write ``DIR/excitation.drv`` (``drive_options`` go to
    :func:`write_identification_drive`) and wait.  Later calls: wait while no
    ``DIR/excitation_response.{rsp,h5,csv}`` exists, else read it and estimate the FRF from the
    pair (:func:`rpc.identify.identify_from_records`).  ``band`` given and different from the one
    the drive was made for is refused."""
    from ..identify import ExcitationPlan, check_drive_limits, identify_from_records
    from ..io import read_rpc3

    say = progress or (lambda m: None)
    directory = Path(directory)
    drive_path = directory / EXCITATION_DRIVE
    record = _alternatives(directory, EXCITATION_RESPONSE)
    wait = (f"waiting: play {drive_path} on the rig and record {record}, then run this command again")
    if not drive_path.exists():
        opts = dict(drive_options)
        if band is not None:
            opts["band"] = band
        path, info = write_identification_drive(directory, **opts)
        say(f"wrote {path} ({info['header']['RPCTK_EXCITATION']}, scale {info['scale']:.3g})")
        return ExternalIdentification(True, wait, path, record,
                                      files=[{"role": "drive", "file": str(path), "sha256": file_hash(path)}])
    resp_path = find_response(directory, EXCITATION_RESPONSE)
    if resp_path is None:
        return ExternalIdentification(True, wait, drive_path, record)
    drive = read_rpc3(drive_path)
    header = drive.meta.get("rpc3_header", {})
    try:
        rec_band = tuple(float(v) for v in header["RPCTK_BAND_HZ"].split("-"))
    except (KeyError, ValueError):
        raise ExternalError(f"{drive_path}: no RPCTK_BAND_HZ entry: not an identification drive "
                            "written by 'rpc identify --external'") from None
    if band is not None and tuple(map(float, band)) != rec_band:
        raise ExternalError(f"{drive_path} was made for the band {rec_band[0]:g}-{rec_band[1]:g} Hz, "
                            f"not {band[0]:g}-{band[1]:g} Hz")
    design = excitation_design(drive, header)
    resp = read_response(resp_path, channels=responses, fs=drive.fs, n_samples=drive.n_samples)
    files = [{"role": "drive", "file": str(drive_path), "sha256": file_hash(drive_path)},
             {"role": "response", "file": str(resp_path), "sha256": file_hash(resp_path),
              "received_utc": _utc()}]
    say(f"estimating the FRF from {drive_path.name} and {resp_path.name} ...")
    rms = np.array([float(v) for v in header.get("RPCTK_LEVEL_RMS_M", "nan").split(",")])
    plan = ExcitationPlan(rms, None, header.get("RPCTK_LEVEL_SOURCE", "as recorded in the drive file"))
    limits = check_drive_limits(drive, default_actuator().half_stroke)
    limits["scale"] = float(header.get("RPCTK_SCALE", "1"))
    res = identify_from_records(
        drive, resp, design, band=rec_band, estimator=estimator, controller="external",
        controller_description=f"external rig (files in {directory})", plan=plan, limits=limits,
        meta={"scale": limits["scale"], "seed": header.get("RPCTK_SEED"),
              "excitation_design": {"type": "MultisineDesign" if design is not None else "random",
                                    "layout": header.get(_LAYOUT_KEY)},
              "external": {"directory": str(directory), "files": files}})
    return ExternalIdentification(False, "identified", drive_path, record, result=res, files=files)


# -- iteration ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class ExternalStep:
    """One call of :func:`iterate_external`.

    ``status``: ``"waiting"`` (play ``drive_file``, record ``record``), ``"converged"``,
    ``"not_converged"`` (max_iter), ``"stopped"`` (a drive over the limit) or ``"aborted"``
    (the recorded response left an abort level: not used, the run file unchanged); ``result`` the
    run so far (an :class:`rpc.iteration.IterationResult`); ``files`` every drive played and
    response received, with SHA-256."""

    status: str
    message: str
    result: Any
    drive_file: Path | None = None
    record: str | None = None
    files: list[dict[str, Any]] = field(default_factory=list)
    final_drive: Path | None = None

    def summary(self) -> dict[str, Any]:
        out = self.result.summary()
        out["message"] = self.message
        out["external"] = {"status": self.status, "drive_to_play": None if self.drive_file is None
                           else str(self.drive_file), "response_expected": self.record,
                           "final_drive": None if self.final_drive is None else str(self.final_drive),
                           "files": self.files}
        return out


def _scan_responses(directory: Path) -> dict[int, list[Path]]:
    out: dict[int, list[Path]] = {}
    if directory.is_dir():
        for p in directory.iterdir():
            m = _RESPONSE_RE.match(p.name)
            if m and p.is_file():
                out.setdefault(int(m.group(1)), []).append(p)
    return out


def iterate_external(target: TimeHistory, settings: Any = None, *, directory: str | Path,
                     state_path: str | Path, frf: Any = None, progress: Progress | None = None,
                     half_stroke: float | None = None, restart: bool = False) -> ExternalStep:
    """One call of the iteration on an external rig (see the module doc and docs/lab.md).

    Fresh (no ``state_path``): needs ``frf``; writes ``DIR/drive_001.drv`` and the run file.
    Later calls: read ``DIR/response_NNN.*`` for the pending drive NNN, compute the metrics and
    the next drive (the same laws and step as :func:`rpc.iteration.iterate`), write
    ``drive_{NNN+1}.drv`` and the run file; or stop (converged: ``drive_final.drv``; max_iter;
    a drive over the limit, not written).  ``restart``: start afresh even if ``state_path``
    exists (the folder must still hold no drive or response files).  A refusal writes nothing."""
    from ..io import read_run, write_timehistory_any
    from ..iteration import IterationRecord, IterationSettings, prepare_target
    from ..iteration._lines import record_frf
    from ..iteration._fingerprint import check_resume_settings
    from ..iteration._loop import _result, converged_message, not_converged_message
    from ..iteration._preplay import check_recorded, preplay_line
    from innerloop import RigAbortError
    from ..iteration._state import load_state, save_state
    from ..iteration._specimen import specimen_for
    from ..iteration._step import check_next, check_retreating, drive_history, keeps_result, \
        measure_step, result_iteration, setup_run

    say = progress or (lambda m: None)
    import time
    t_start = time.perf_counter()
    cfg = settings if settings is not None else IterationSettings()
    directory, state_path = Path(directory), Path(state_path)
    act = default_actuator()
    hs = act.half_stroke if half_stroke is None else float(half_stroke)
    yt = prepare_target(target, cfg.channels)
    run = setup_run(yt, cfg, "external", hs, act.rated_current)
    settings_rec = run.settings_record()
    # the improved law's physical model, when the lab's response files hold the plate positions
    nominal = specimen_for(cfg, run.chans, run.n)
    settings_rec["specimen"] = None if nominal is None else nominal.source_hash
    Law, w = run.law_class, cfg.weight_array()
    record_of = lambda k: _alternatives(directory, response_stem(k))  # noqa: E731

    fresh = restart or not state_path.exists()
    if fresh:
        if frf is None:
            raise ExternalError("a fresh external run needs the FRF (--frf FILE): identify the lab's "
                                "rig first with 'rpc identify --external DIR'")
        stale = sorted([p.name for p in directory.glob("drive_*.drv")]
                       + [p.name for ps in _scan_responses(directory).values() for p in ps]) \
            if directory.is_dir() else []
        if stale:
            raise ExternalExistsError(f"{directory} already holds {', '.join(stale[:3])}"
                                      f"{' ...' if len(stale) > 3 else ''}: use an empty folder for a new run")
        law = Law.start(record_frf(frf, run.chans, run.f, run.inb, cfg.band, say), gain=cfg.gain,
                        weights=w, band_lines=run.inb)
        if nominal is not None:
            law.use_specimen(nominal, run.chans)
        U, k_done, records, files = law.first_drive(run.Yt), 0, [], []
        drive_th = resp_th = None
        converged, limits_ok, message = False, True, ""
        ext: dict[str, Any] = {"directory": str(directory), "pending": None, "files": files}
        directory.mkdir(parents=True, exist_ok=True)
        done = False
    else:
        try:
            run_file = read_run(state_path)
        except (ValueError, OSError) as exc:
            raise ExternalError(f"{state_path}: cannot read the run file ({exc})") from None
        ext = run_file.meta.get("external")
        if not isinstance(ext, dict):
            raise ExternalError(f"{state_path} is not an external run (no 'external' record); "
                                "give another run file")
        # the folder may have moved with the run file (it is recorded anew); the pending drive's
        # SHA-256 below makes sure it is the same campaign
        ext["directory"] = str(directory)
        st, saved, hist, drive_th, resp_th = load_state(state_path)
        check_resume_settings(saved, settings_rec, state_path)
        saved_t = run_file.signals.get("target")
        if saved_t is None or saved_t.data.shape != yt.data.shape or not np.array_equal(saved_t.data, yt.data):
            raise ExternalError(f"the target differs from the one {state_path} was started with")
        records = [IterationRecord.from_dict(h) for h in hist]
        files = list(ext.get("files", []))
        law = Law.from_state(st, weights=w, band_lines=run.inb)
        if nominal is not None:
            law.use_specimen(nominal, run.chans)
        U, k_done = st["U"], int(st["k"])
        converged, limits_ok = bool(st.get("converged")), bool(st.get("limits_ok", True))
        message = str(st.get("message") or "")
        done = bool(st.get("done"))

    def state_dict(done_: bool) -> dict[str, Any]:
        return {"U": U, **law.state(), "k": k_done, "done": done_, "message": message if done_ else "",
                "limits_ok": limits_ok if done_ else True, "converged": converged if done_ else False}

    def finish(status: str, drive_file=None, record=None, final=None) -> ExternalStep:
        res = _result(cfg, "external", records, drive_th, resp_th, converged, limits_ok, message,
                      run.chans, t_start, run)
        return ExternalStep(status, message, res, drive_file, record, files, final)

    def write_drive(k: int, u: np.ndarray, chk: dict[str, Any]) -> Path:
        from .drivefile import safety_header, safety_record, write_safety_sidecar

        side = directory / safety_name(k)
        rec = safety_record(chk.get("preplay"), run.abort, iteration=k, drive_file=drive_name(k),
                            units=dict(zip(run.chans, run.target.units)))
        p = Path(write_timehistory_any(directory / drive_name(k), drive_history(run, u), force=True,
                                       extra_header=safety_header(rec, side.name)))
        write_safety_sidecar(side, rec, force=True)
        files.append({"iteration": k, "role": "drive", "file": p.name, "sha256": file_hash(p),
                      "written_utc": _utc()})
        files.append({"iteration": k, "role": "safety", "file": side.name, "sha256": file_hash(side),
                      "written_utc": _utc()})
        return p

    def save(done_: bool, pending: int | None) -> None:
        ext["pending"], ext["files"] = pending, files
        save_state(state_path, state_dict(done_), settings_rec, [r.to_dict() for r in records], yt,
                   drive_th, resp_th, extra_meta={"external": ext})

    def next_drive(k: int) -> ExternalStep:
        """Check drive ``k`` (spectrum U), write it and wait; or stop at a limit / max_iter."""
        nonlocal limits_ok, message, U
        if k > cfg.max_iter:
            message = not_converged_message(k_done, records, cfg)
            best = result_iteration(records, cfg.method) if records else None
            if records and best != records[-1].iteration:
                message += f" (result: the best drive, iteration {best})"
            save(True, None)
            return finish("not_converged")
        U, u, chk, over = check_retreating(run, U, k, law, base(), say)
        if over:
            limits_ok, message = False, over + " (not written)"
            say(message)
            save(True, None)
            return finish("stopped")
        say(preplay_line(k, chk.get("preplay")))
        p = write_drive(k, u, chk)
        message = f"waiting: play {p} on the rig and record {record_of(k)}, then run this command again"
        save(False, k)
        return finish("waiting", p, record_of(k))

    def base():
        return None if drive_th is None else (drive_th, resp_th)

    if fresh:
        return next_drive(1)

    pending = ext.get("pending")
    if done or pending is None:
        if converged or not limits_ok or k_done >= cfg.max_iter:
            final = directory / FINAL_DRIVE if converged and (directory / FINAL_DRIVE).exists() else None
            return finish("converged" if converged else ("stopped" if not limits_ok else "not_converged"),
                          final=final)
        message = ""
        return next_drive(k_done + 1)          # --max-iter raised after a run that ran out

    k = int(pending)
    drive_path = directory / drive_name(k)
    rec = {f["iteration"]: f for f in files if f["role"] == "drive"}
    if not drive_path.exists() or file_hash(drive_path) != rec[k]["sha256"]:
        raise ExternalError(f"{drive_path} is missing or changed since it was written (SHA-256 "
                            f"{rec[k]['sha256'][:12]}...): restore it")
    got = {f["iteration"]: f for f in files if f["role"] == "response"}
    for j, paths in sorted(_scan_responses(directory).items()):
        if j > k:
            raise ExternalError(f"{paths[0]} answers drive {j}, which has not been written: waiting for "
                                f"{response_stem(k)} (drive {k}); remove it")
        if j < k and j in got:
            for p in paths:
                if p.name == got[j]["file"] and file_hash(p) != got[j]["sha256"]:
                    raise ExternalError(f"{p} was already used for iteration {j} and has changed since; "
                                        "restore it (the next response is " f"{response_stem(k)})")
    resp_path = find_response(directory, response_stem(k))
    if resp_path is None:
        message = f"waiting: play {drive_path} on the rig and record {record_of(k)}, then run this command again"
        return finish("waiting", drive_path, record_of(k))
    sha = file_hash(resp_path)
    for f in got.values():
        if f["sha256"] == sha:
            raise ExternalError(f"{resp_path} is the same file as {f['file']} (SHA-256 {sha[:12]}...), "
                                f"already used for iteration {f['iteration']}: a response arrived twice")
    resp = read_response(resp_path, channels=run.chans, fs=run.fs, n_samples=run.n,
                         optional=PLATE_CHANNELS if nominal is not None else ())
    try:
        check_recorded(run, resp)         # the lab's rig should have stopped: the run file stays as it was
    except RigAbortError as exc:
        message = (f"iteration {k}: {resp_path.name}: {exc}; not used (the run file is unchanged: "
                   f"replay {drive_path.name}, or raise the level and run again)")
        return finish("aborted", drive_path, record_of(k))

    u, chk, over = check_next(run, U, k, law, base())
    if over:                            # cannot happen: drive k was checked before it was written
        raise ExternalError(over)
    step = measure_step(run, law, k, U, chk, resp)
    records.append(step.record)
    if keeps_result(records, cfg.method):       # the best drive played, never a rejected one
        drive_th, resp_th = drive_history(run, u), step.response
    U, k_done = step.U_next, k
    files.append({"iteration": k, "role": "response", "file": resp_path.name, "sha256": sha,
                  "received_utc": _utc()})
    say(step.line)
    if step.converged:
        converged = True
        message = converged_message(k, step.record, cfg)
        from .drivefile import drive_check_record, write_drive_file

        final = write_drive_file(directory / FINAL_DRIVE, drive_th,
                                 drive_check_record(drive_th, hs, cfg.limits, iteration=k,
                                                    taper_s=cfg.taper_s,
                                                    error_window_s=run.error_window_s), force=True)
        files.append({"iteration": k, "role": "final_drive", "file": final.name,
                      "sha256": file_hash(final), "written_utc": _utc()})
        save(True, None)
        return finish("converged", final=final)
    return next_drive(k + 1)
