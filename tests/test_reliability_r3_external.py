"""Reliability, round three (issue 25), the loop of files with a lab (docs/lab.md): what ended
in a false success.

- ``rpc identify --external``: a flat (all-zero) response, a response left over from an earlier
  identification drive, an ``excitation.drv`` edited or re-made since it was written (its SHA-256
  is recorded in ``DIR/excitation.json``);
- ``rpc iterate --external``: after convergence ``drive_final.drv`` missing or changed; responses
  all zero, spindle channels in ``g``, a new recording of drive 1 saved as ``response_002``;
- ``rpc iterate --frf``: an FRF in other units than the target (refused), an FRF identified with
  another inner loop than ``--controller`` (one warning line).

``rpc play --rig ideal`` is the lab.  Every refusal: one ``rpc: error:`` line, a non-zero exit,
the files already there (run file, responses, drives) byte for byte as they were.
"""

from __future__ import annotations

import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from plant.signals import TimeHistory
from rpc.cli import main
from rpc.io import read_frf, read_timehistory_any, write_frf, write_timehistory_any

pytestmark = pytest.mark.rig

# a small identification design: 2 realisations of a 2 s multisine (48 s of drive)
IDENT = ("--duration", "2", "--realisations", "2", "--no-plots")


def rpc(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


def _snapshot(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def _one_error(res, code: int, *texts: str) -> str:
    assert res.exit_code == code, res.output
    errors = [ln for ln in res.stderr.splitlines() if ln.startswith("rpc: error:")]
    assert len(errors) == 1, res.stderr
    assert "Traceback" not in res.output and "Warning" not in res.stderr, res.stderr
    for t in texts:
        assert t in errors[0], errors[0]
    return errors[0]


@pytest.fixture(scope="module")
def road(tmp_path_factory, short_road_target) -> Path:
    from rpc.targets import write_road_target

    p = tmp_path_factory.mktemp("road") / "road.h5"
    write_road_target(p, short_road_target)
    return p


@pytest.fixture(scope="module")
def frfs(tmp_path_factory, short_road_target) -> dict[str, Path]:
    """FRF files identified on the ideal rig with each inner loop (metadata: controller, rig)."""
    from rpc.identify import identify_rig, write_identification

    base = tmp_path_factory.mktemp("frfs")
    out = {}
    for c in ("pid", "nlc"):
        out[c] = base / f"{c}.h5"
        write_identification(identify_rig(c, rig="ideal", target=short_road_target, n_realisations=2),
                             out[c], plots=False)
    return out


# -- 1. rpc identify --external ------------------------------------------------------------------
@pytest.fixture(scope="module")
def ident_lab(tmp_path_factory, road) -> Path:
    """A lab folder holding excitation.drv (written by the first call) and the ideal rig's
    response to it; the second call identifies (exit 0)."""
    base = tmp_path_factory.mktemp("ident")
    lab = base / "lab"
    res = rpc("identify", "--external", lab, "--target", road, *IDENT, "-o", base / "frf.h5")
    assert res.exit_code == 5, res.output
    assert rpc("play", "--rig", "ideal", lab / "excitation.drv", "-o", lab / "excitation_response.rsp",
               "--controller", "pid").exit_code == 0
    res = rpc("identify", "--external", lab, "--target", road, *IDENT, "-o", base / "ok.h5")
    assert res.exit_code == 0, res.output                    # the pair as written and recorded
    return lab


def _copy_lab(lab: Path, tmp_path: Path) -> Path:
    return Path(shutil.copytree(lab, tmp_path / "lab"))


def test_identify_external_refuses_flat_response(tmp_path, ident_lab, road):
    lab = _copy_lab(ident_lab, tmp_path)
    r = read_timehistory_any(lab / "excitation_response.rsp")
    write_timehistory_any(lab / "excitation_response.rsp", TimeHistory(np.zeros_like(r.data), r.fs, r.names,
                                                                       r.units), force=True)
    before = _snapshot(lab)
    res = rpc("identify", "--external", lab, "--target", road, *IDENT, "-o", tmp_path / "frf.h5")
    _one_error(res, 1, "excitation_response.rsp", "no signal in spindle_FL_acc", "dead DAQ")
    assert not (tmp_path / "frf.h5").exists() and _snapshot(lab) == before


def test_identify_external_refuses_a_response_to_an_earlier_drive(tmp_path, ident_lab, road):
    """excitation.drv removed and made again (another seed) beside the old response: the new
    drive is not written (the response answers the old one), so the pair is never estimated."""
    lab = _copy_lab(ident_lab, tmp_path)
    (lab / "excitation.drv").unlink()
    before = _snapshot(lab)
    res = rpc("identify", "--external", lab, "--target", road, *IDENT, "--seed", 1, "-o", tmp_path / "frf.h5")
    _one_error(res, 3, "excitation_response.rsp answers an earlier identification drive")
    assert _snapshot(lab) == before and not (lab / "excitation.drv").exists()
    assert not (tmp_path / "frf.h5").exists()


@pytest.mark.parametrize("how", ["edited", "remade"])
def test_identify_external_refuses_a_changed_excitation(tmp_path, ident_lab, road, how):
    lab = _copy_lab(ident_lab, tmp_path)
    drv = lab / "excitation.drv"
    if how == "edited":                     # a hand edit inside the data: the file still reads
        b = bytearray(drv.read_bytes())
        for i in range(len(b) - 40000, len(b) - 30000):
            b[i] = (b[i] + 1) % 256
        drv.write_bytes(bytes(b))
    else:                                   # made again elsewhere (seed 1) and copied over
        other = tmp_path / "other"
        assert rpc("identify", "--external", other, "--target", road, *IDENT, "--seed", 1,
                   "-o", tmp_path / "x.h5").exit_code == 5
        shutil.copy(other / "excitation.drv", drv)
    before = _snapshot(lab)
    res = rpc("identify", "--external", lab, "--target", road, *IDENT, "-o", tmp_path / "frf.h5")
    _one_error(res, 1, "excitation.drv has changed since it was written", "SHA-256")
    assert not (tmp_path / "frf.h5").exists() and _snapshot(lab) == before


def test_identify_external_refuses_excitation_without_record(tmp_path, ident_lab, road):
    lab = _copy_lab(ident_lab, tmp_path)
    (lab / "excitation.json").unlink(missing_ok=True)      # (older drives have none)
    res = rpc("identify", "--external", lab, "--target", road, *IDENT, "-o", tmp_path / "frf.h5")
    _one_error(res, 1, "no excitation.json")
    assert not (tmp_path / "frf.h5").exists()


# -- 2. drive_final.drv after convergence ------------------------------------------------------
@pytest.fixture(scope="module")
def converged_run(tmp_path_factory, road, frfs) -> Path:
    """An external PID run converged at the loosest tolerance, 20 % (MAX_TOL_PCT; drive 1 is at
    ~23 %, so a drive or two more are played)."""
    base = tmp_path_factory.mktemp("converged")
    lab, run = base / "lab", base / "run.h5"
    args = ("iterate", "--target", road, "--frf", frfs["pid"], "--external", lab, "--tol", "20%", "-o", run)
    for k in range(1, 5):
        res = rpc(*args)
        if res.exit_code != 5:
            break
        assert rpc("play", "--rig", "ideal", lab / f"drive_{k:03d}.drv", "-o", lab / f"response_{k:03d}.rsp",
                   "--controller", "pid").exit_code == 0
    assert res.exit_code == 0 and (lab / "drive_final.drv").exists(), res.output
    return base


@pytest.mark.parametrize("how", ["deleted", "edited"])
def test_converged_run_checks_final_drive(tmp_path, converged_run, road, frfs, how):
    w = Path(shutil.copytree(converged_run, tmp_path / "w"))
    args = ("iterate", "--target", road, "--frf", frfs["pid"], "--external", w / "lab", "--tol", "20%",
            "-o", w / "run.h5")
    res = rpc(*args)
    assert res.exit_code == 0 and "converged" in res.stdout and "final drive" in res.stdout   # as written
    final = w / "lab" / "drive_final.drv"
    if how == "deleted":
        final.unlink()
    else:
        d = read_timehistory_any(final)
        write_timehistory_any(final, TimeHistory(d.data * 1.5, d.fs, d.names, d.units), force=True)
    before = _snapshot(w)
    line = _one_error(rpc(*args), 1, "drive_final.drv", "missing" if how == "deleted" else "has changed")
    assert "rpc convert --group drive_final" in line
    assert _snapshot(w) == before


# -- 3. responses a lab should not send --------------------------------------------------------
@pytest.fixture(scope="module")
def waiting_run(tmp_path_factory, road, frfs) -> Path:
    """An external PID run waiting for response_002 (response_001 played and used)."""
    base = tmp_path_factory.mktemp("waiting")
    lab, run = base / "lab", base / "run.h5"
    args = ("iterate", "--target", road, "--frf", frfs["pid"], "--external", lab, "-o", run)
    assert rpc(*args).exit_code == 5
    assert rpc("play", "--rig", "ideal", lab / "drive_001.drv", "-o", lab / "response_001.rsp",
               "--controller", "pid").exit_code == 0
    res = rpc(*args)
    assert res.exit_code == 5 and "response_002.rsp" in res.stdout, res.output
    # the true response to drive 2 (kept outside the folder)
    assert rpc("play", "--rig", "ideal", lab / "drive_002.drv", "-o", base / "true_002.rsp",
               "--controller", "pid").exit_code == 0
    return base


def _with(th: TimeHistory, data=None, units=None) -> TimeHistory:
    return TimeHistory(th.data if data is None else data, th.fs, th.names, th.units if units is None else units)


@pytest.mark.parametrize("case", ["zeros", "g", "replayed", "near_replay"])
def test_external_response_refused(tmp_path, waiting_run, road, case):
    w = Path(shutil.copytree(waiting_run, tmp_path / "w"))
    lab = w / "lab"
    r2 = read_timehistory_any(w / "true_002.rsp")
    r1 = read_timehistory_any(lab / "response_001.rsp")
    out = lab / "response_002.rsp"
    if case == "zeros":                    # a dead DAQ
        write_timehistory_any(out, _with(r2, data=np.zeros_like(r2.data)))
        texts = ("no signal in spindle_FL_acc", "dead DAQ")
    elif case == "g":                      # spindle channels labelled g, the values in g
        acc = np.array([n.endswith("_acc") and n.startswith(("spindle_", "body_")) and "pitch" not in n
                        and "roll" not in n for n in r2.names])
        data = np.where(acc[:, None], r2.data / 9.80665, r2.data)
        units = tuple("g" if a else u for a, u in zip(acc, r2.units))
        write_timehistory_any(out, _with(r2, data=data, units=units))
        texts = ("spindle_FL_acc", "in 'g'", "expected m/s^2", "9.80665")
    elif case == "replayed":               # drive 1 played again on the (deterministic) ideal rig,
        out = lab / "response_002.h5"      # saved as HDF5: other bytes (not caught by SHA-256)
        assert rpc("play", "--rig", "ideal", lab / "drive_001.drv", "-o", out, "--controller", "pid").exit_code == 0
        texts = ("nearly the same as response_001.rsp", "drive 1")
    else:                                  # drive 1 recorded again on a noisy rig: 0.5 % noise
        rng = np.random.default_rng(0)
        rms = np.sqrt(np.mean(r1.data ** 2, axis=1, keepdims=True))
        write_timehistory_any(out, _with(r1, data=r1.data + 0.005 * rms * rng.standard_normal(r1.data.shape)))
        texts = ("nearly the same as response_001.rsp", "drive 1")
    before = _snapshot(w)
    res = rpc("iterate", "--target", road, "--external", lab, "-o", w / "run.h5")
    _one_error(res, 1, out.name, *texts)
    assert _snapshot(w) == before


def test_external_true_response_accepted(tmp_path, waiting_run, road):
    """The guard's other side: the rig's response to drive 2 is used (drive 3 written)."""
    w = Path(shutil.copytree(waiting_run, tmp_path / "w"))
    shutil.copy(w / "true_002.rsp", w / "lab" / "response_002.rsp")
    res = rpc("iterate", "--target", road, "--external", w / "lab", "-o", w / "run.h5")
    assert res.exit_code == 5 and "drive_003.drv" in res.stdout, res.output


# -- 4. the FRF against the target and the inner loop ----------------------------------------
def test_frf_in_other_units_than_target_refused(tmp_path, road, frfs):
    f = read_frf(frfs["pid"])
    g = write_frf(tmp_path / "g.h5", replace(f, output_units=("g",) * f.n_outputs))
    res = rpc("iterate", "--target", road, "--frf", g, "--rig", "ideal", "--controller", "pid",
              "--max-iter", 1, "-o", tmp_path / "run.h5")
    _one_error(res, 1, "spindle_FL_acc is in 'g', the target's in 'm/s^2'")
    assert not (tmp_path / "run.h5").exists()


def test_frf_units_refused_from_python(tmp_path, short_road_target, frfs):
    """The same rule in the engine (rpc.lab.iterate_external, rpc.iteration.iterate)."""
    from rpc.iteration import IterationError, IterationSettings
    from rpc.lab import iterate_external

    f = read_frf(frfs["pid"])
    g = replace(f, output_units=("m/s^2", "g", "m/s^2", "m/s^2"))
    with pytest.raises(IterationError, match="spindle_FR_acc is in 'g'"):
        iterate_external(short_road_target.responses, IterationSettings(), directory=tmp_path / "lab",
                         state_path=tmp_path / "run.h5", frf=g)
    assert not (tmp_path / "run.h5").exists() and not (tmp_path / "lab" / "drive_001.drv").exists()


def test_frf_of_another_controller_warns(tmp_path, road, frfs):
    assert read_frf(frfs["nlc"]).meta["controller"] == "nlc"
    res = rpc("iterate", "--target", road, "--frf", frfs["nlc"], "--rig", "ideal", "--controller", "pid",
              "--max-iter", 1, "-o", tmp_path / "run.h5")
    assert res.exit_code in (0, 4), res.output
    warn = [ln for ln in res.stderr.splitlines() if "warning" in ln and "controller" in ln]
    assert len(warn) == 1 and "nlc" in warn[0] and "pid" in warn[0], res.stderr
    same = rpc("iterate", "--target", road, "--frf", frfs["pid"], "--rig", "ideal", "--controller", "pid",
               "--max-iter", 1, "-o", tmp_path / "run2.h5")
    assert same.exit_code in (0, 4) and "warning" not in same.stderr, same.stderr


def test_read_response_units_against_the_target(tmp_path):
    """A channel in another unit than the target's is refused by name; m/s2 is m/s^2."""
    from rpc.lab import ExternalError, read_response

    t = np.arange(2048) / 1024.0
    data = np.array([np.sin(2 * np.pi * 3 * t), np.cos(2 * np.pi * 2 * t)])
    p = write_timehistory_any(tmp_path / "r.h5", TimeHistory(data, 1024.0, ("spindle_FL_acc", "body_pitch_acc"),
                                                              ("m/s2", "deg/s^2")))
    kw = dict(channels=("spindle_FL_acc", "body_pitch_acc"), fs=1024.0, n_samples=2048)
    assert read_response(p, units=("m/s^2", "deg/s^2"), **kw).n_samples == 2048
    with pytest.raises(ExternalError, match=r"body_pitch_acc is in 'deg/s\^2', the target's in 'rad/s\^2'"):
        read_response(p, units=("m/s^2", "rad/s^2"), **kw)


def test_new_identification_drive_refused_beside_a_response(tmp_path, ident_lab):
    """From Python too: write_identification_drive(force=True) over a drive the lab answered."""
    from rpc.lab import ExternalExistsError, write_identification_drive

    lab = _copy_lab(ident_lab, tmp_path)
    before = _snapshot(lab)
    with pytest.raises(ExternalExistsError, match="answers an earlier identification drive"):
        write_identification_drive(lab, duration=2.0, n_realisations=2, seed=1, force=True)
    assert _snapshot(lab) == before


def test_identify_external_refuses_a_stale_response_to_a_remade_drive(tmp_path, ident_lab, road):
    """The response moved away, excitation.drv and its record removed and made again (seed 1),
    then the old recording put back: the records tie the drive to itself, not the response to
    the drive, so the pair's own coherence must show that it does not answer this drive."""
    lab = _copy_lab(ident_lab, tmp_path)
    old = tmp_path / "old.rsp"
    shutil.move(lab / "excitation_response.rsp", old)
    (lab / "excitation.drv").unlink()
    (lab / "excitation.json").unlink()
    assert rpc("identify", "--external", lab, "--target", road, *IDENT, "--seed", 1,
               "-o", tmp_path / "frf.h5").exit_code == 5
    shutil.copy(old, lab / "excitation_response.rsp")
    before = _snapshot(lab)
    res = rpc("identify", "--external", lab, "--target", road, *IDENT, "--seed", 1, "-o", tmp_path / "frf.h5")
    _one_error(res, 1, "does not answer excitation.drv", "multiple coherence")
    assert not (tmp_path / "frf.h5").exists() and _snapshot(lab) == before
