"""The rig identified through files: the identification drive written for the lab to play
(``DIR/excitation.drv``, its design in the RPC III header), and the FRF estimated from the drive
and the response the lab recorded (``rpc identify --external``, docs/lab.md)."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from plant.channels import SPINDLE_CHANNELS
from plant.parameters import default_actuator, file_hash
from plant.signals import TimeHistory

from .responses import (EXCITATION_DRIVE, EXCITATION_RECORD, EXCITATION_RESPONSE, RESPONSE_SUFFIXES,
                        ExternalError, ExternalExistsError, Progress, _alternatives, _utc, find_response,
                        read_response)

__all__ = ["write_identification_drive", "excitation_design", "identify_external", "ExternalIdentification",
           "external_identification_files"]

_LAYOUT_KEY = "RPCTK_EXCITATION_LAYOUT"


def external_identification_files(directory: str | Path) -> list[tuple[str, Path]]:
    """The files of ``DIR`` an external identification reads, as (label, path): the drive
    ``DIR/excitation.drv`` and each name the lab's response may have
    (``DIR/excitation_response.rsp``, ``.h5``, ``.csv``), whether they exist yet or not; an
    output is never one of them (:func:`rpc._guard.refuse_same_file`)."""
    d = Path(directory)
    return [("identification drive", d / EXCITATION_DRIVE),
            *(("lab's recorded response", d / (EXCITATION_RESPONSE + s)) for s in RESPONSE_SUFFIXES)]


def write_identification_drive(directory: str | Path, *, excitation: str = "multisine",
                               band: tuple[float, float] = (0.5, 50.0), level: str | float = "auto",
                               target: Any = None, duration: float | None = None, seed: int = 0,
                               n_realisations: int = 4, n_periods: int = 2, n_transient: int = 1,
                               half_stroke: float | None = None, force: bool = False) -> tuple[Path, dict[str, Any]]:
    """Write ``DIR/excitation.drv``: the identification drive (multisine or random noise, faded
    in and out so that it starts and ends at rest), scaled within the drive limits (peak
    position, the identification's velocity limit, the iteration's command acceleration limit),
    its design in the RPC III header (``RPCTK_*`` keys), and beside it ``DIR/excitation.json``
    (its SHA-256 and the time it was written: :func:`identify_external` refuses a drive that has
    changed since).  Refused (:class:`ExternalExistsError`, even with ``force``) while
    ``DIR/excitation_response.*`` exists: it answers an earlier drive.  Returns the path and the
    design."""
    from ..identify import (DEFAULT_FS, _make_excitation, check_drive_limits, plan_excitation)
    from ..io import write_timehistory_any
    from ..iteration import LIMITS, check_drive

    directory = Path(directory)
    stale = find_response(directory, EXCITATION_RESPONSE) if directory.is_dir() else None
    if stale is not None:       # it would be paired with the new drive
        raise ExternalExistsError(f"{stale} answers an earlier identification drive: move it away before a "
                                  f"new {EXCITATION_DRIVE} is written (or restore the {EXCITATION_DRIVE} it "
                                  "answers)")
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
    path = Path(write_timehistory_any(directory / EXCITATION_DRIVE, drive, force=force, extra_header=header))
    try:
        _write_record(directory, path)
    except BaseException:
        path.unlink(missing_ok=True)     # no drive without its record: the next call writes both again
        raise
    return path, {"header": header, "limits": chk, "scale": float(scale), "plan": plan}


def _write_record(directory: Path, drive_path: Path) -> None:
    import json

    from ..io._atomic import atomic_output

    rec = {"format": "rpc-toolkit excitation record", "version": 1, "file": drive_path.name,
           "sha256": file_hash(drive_path), "written_utc": _utc()}
    with atomic_output(directory / EXCITATION_RECORD, force=True) as tmp:
        tmp.write_text(json.dumps(rec, indent=2))


def _check_excitation(directory: Path, drive_path: Path, resp_path: Path | None) -> str:
    """The SHA-256 of ``DIR/excitation.drv``, refused when it differs from the one recorded in
    ``DIR/excitation.json`` when it was written (a drive edited, or re-made elsewhere), or when
    there is no record."""
    import json

    rec_path = directory / EXCITATION_RECORD
    again = (f"remove {drive_path.name}" + (f" and {resp_path.name}" if resp_path else "")
             + " and run this command again for a new identification drive")
    try:
        rec = json.loads(rec_path.read_text())
        want = str(rec["sha256"])
    except FileNotFoundError:
        raise ExternalError(f"{drive_path}: no {rec_path.name} beside it (the SHA-256 recorded when "
                            f"'rpc identify --external' wrote it), so it cannot be checked; {again}") from None
    except (OSError, ValueError, KeyError, TypeError):
        raise ExternalError(f"{rec_path}: not a record written by 'rpc identify --external'; {again}") from None
    got = file_hash(drive_path)
    if got != want:
        raise ExternalError(f"{drive_path} has changed since it was written (SHA-256 {got[:12]}..., "
                            f"{want[:12]}... when written, {rec_path.name}): restore it, or {again}")
    return got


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
    drive_sha = _check_excitation(directory, drive_path, resp_path)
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
    files = [{"role": "drive", "file": str(drive_path), "sha256": drive_sha},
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
    _check_answers(res, resp_path, drive_path)
    return ExternalIdentification(False, "identified", drive_path, record, result=res, files=files)


MIN_EXPLAINED = 0.5
"""Least share of a response the drive must explain (the median over the band of the true
multiple coherence) for the pair to be an identification: below it the FRF is more noise than
rig, and a recording of another drive explains nothing."""


def unrelated_coherence(frf: Any) -> float | None:
    """The multiple coherence an estimate shows between signals that are not related at all: its
    bias ``n_in / K`` over ``K`` independent records (``K`` = realisations x experiments for a
    multisine BLA, Welch averages for H1/H2/Hv; :func:`identification.estimate_bla`).  None when
    the estimate does not say.  Measured (issue 25, ideal rig, PID + dp): a stale recording gave
    medians 0.18-0.22 at K = 16 (bias 0.25) and 0.49-0.60 at K = 8 (0.5); the right one 0.99."""
    est = frf.meta.get("estimation", frf.meta)
    k = (frf.n_realisations or 0) * est.get("n_experiments", 0) if frf.estimator == "BLA" \
        else est.get("n_averages", 0)
    return frf.n_inputs / k if k and k > frf.n_inputs else None


def _check_answers(res: Any, resp_path: Path, drive_path: Path) -> None:
    """Refuse a response that does not answer the drive (a stale recording, another drive's
    response, a DAQ recording something else): the median multiple coherence over the band below
    ``b + (1 - b) MIN_EXPLAINED`` on a channel, ``b`` the estimate's :func:`unrelated_coherence`.
    The SHA-256 records tie the drive to itself; only the pair's own coherence ties the response
    to the drive."""
    frf = res.frf
    b = unrelated_coherence(frf)
    if frf.multiple_coherence is None or b is None:
        return
    floor = b + (1.0 - b) * MIN_EXPLAINED
    m = (frf.freq >= res.band[0]) & (frf.freq <= res.band[1])
    med = np.median(frf.multiple_coherence[:, m], axis=1)
    low = [f"{n} {v:.2f}" for n, v in zip(frf.output_names, med) if v < floor]
    if low:
        raise ExternalError(
            f"{resp_path} does not answer {drive_path.name}: median multiple coherence over "
            f"{res.band[0]:g}-{res.band[1]:g} Hz {', '.join(low)}, below {floor:.2f} (unrelated "
            f"signals give {b:.2f} with this design, a response recorded for this drive about 0.99 "
            f"on the simulated rig): a recording of an earlier drive? play {drive_path} and record "
            f"again")
