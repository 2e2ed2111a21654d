"""Issue 25, reliability round three: tracebacks and unclear errors, and the study's local Dask
cluster (security).  Each case ends in one clear line and a non-zero exit, or in the right
result, with nothing written that should not be."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import textwrap
import warnings
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from click.testing import CliRunner

REPO = Path(__file__).resolve().parents[1]
SOREL = REPO / "data" / "roads" / "sorel_iri_profile_1.txt"
RPC3_SAMPLE = REPO / "tests" / "data" / "rpc3" / "pyRPC3_test1.rsp"
EXAMPLE_STUDY = REPO / "data" / "studies" / "example.toml"


def _main():
    from rpc.cli import main

    return main


def _stderr_lines(res) -> list[str]:
    return [ln for ln in res.stderr.splitlines() if ln.strip()]


# -- disk full: one clean line, no h5py "Exception ignored ... Traceback" -------------------------
@pytest.fixture
def small_disk(tmp_path):
    """A 4 MB tmpfs (root only): a disk that fills up."""
    if os.geteuid() != 0:
        pytest.skip("mounting a tmpfs needs root")
    mnt = tmp_path / "small"
    mnt.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=4m", "tmpfs", str(mnt)],
                       capture_output=True, text=True)
    if r.returncode:
        pytest.skip(f"cannot mount a tmpfs: {r.stderr.strip()}")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", "-l", str(mnt)], capture_output=True)


_FILL_SCRIPT = textwrap.dedent("""
    import os, sys
    import numpy as np
    from plant.signals import TimeHistory
    from rpc.cli._common import _os_message
    from rpc.io import write_run

    mnt, lo, hi, step = sys.argv[1], *map(int, sys.argv[2:5])
    rng = np.random.default_rng(0)
    names = ("spindle_FL_acc", "spindle_FR_acc", "spindle_RR_acc", "spindle_RL_acc")

    def th(n):
        return TimeHistory(rng.normal(size=(4, n)), 1024.0, names, ("m/s^2",) * 4)

    # the shapes of a run file of rpc compare (a 5 s target, one drive)
    arrays = {"U": rng.normal(size=(4, 3739)) + 1j, "H0": rng.normal(size=(4, 4, 362)) + 1j,
              "Hinv": rng.normal(size=(4, 4, 362)) + 1j, "beta_line": rng.normal(size=3739),
              "rms_error_pct": rng.normal(size=(1, 4))}
    signals = {"target": th(5428), "drive_final": th(7476), "response_final": th(7476)}
    meta = {"note": "x" * 4000}
    out = os.path.join(mnt, "run.h5")
    for kb in range(lo, hi, step):
        with open(os.path.join(mnt, "filler"), "wb") as fh:
            fh.write(b"\\0" * (kb * 1024))
        print(f"=== {kb}", file=sys.stderr, flush=True)
        try:
            write_run(out, arrays, signals, meta, force=True)
        except OSError as exc:        # what the rpc group prints: one line
            print("rpc: error: " + _os_message(exc), file=sys.stderr, flush=True)
        os.unlink(os.path.join(mnt, "filler"))
        if os.path.exists(out):
            os.unlink(out)
        left = os.listdir(mnt)
        if left:
            print(f"=== left {left}", file=sys.stderr, flush=True)
    print("=== done", file=sys.stderr, flush=True)
""")


def test_disk_full_during_hdf5_write_is_one_line(small_disk, tmp_path):
    """An HDF5 run file (the shapes ``rpc compare`` writes, ~1.1 MB) on a disk that fills at
    every point of the write (the free space swept from ~1.3 MB to nothing in 4 kB steps, in one
    process): each write ends in the file or in one ``OSError``, printed as the rpc group's one
    line; never an h5py ``Exception ignored ... Traceback`` (HDF5's objects retrying their
    flush when garbage-collected), never a crash of the interpreter, nothing left behind."""
    script = tmp_path / "fill.py"
    script.write_text(_FILL_SCRIPT)
    r = subprocess.run([sys.executable, str(script), str(small_disk), "2800", "4096", "4"],
                       capture_output=True, text=True, timeout=600, cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-3000:]
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert lines[-1] == "=== done"
    stray = [ln for ln in lines if not ln.startswith(("=== ", "rpc: error: "))]
    assert not stray, "\n".join(stray[:20])
    errors = [ln for ln in lines if ln.startswith("rpc: error: ")]
    assert errors and all("no space left on device" in ln for ln in errors), errors[:3]
    assert all("/run.h5: " in ln for ln in errors), errors[:3]     # the file, not its temp name
    assert not [ln for ln in lines if ln.startswith("=== left")]


def test_hdf5_writers_bytes_unchanged(tmp_path, monkeypatch):
    """The writers build small files in memory: the bytes are those of a file written in place
    (the same HDF5 layout; the ``created`` time stamp held fixed)."""
    import datetime as dt

    from plant.signals import TimeHistory
    from rpc.io import read_signals, write_signals
    import rpc.io.hdf5 as H

    th = TimeHistory(np.random.default_rng(1).normal(size=(4, 3000)), 1024.0,
                     ("a", "b", "c", "d"), ("m",) * 4, meta={"x": 1})
    class Fixed(dt.datetime):
        @classmethod
        def now(cls, tz=None):
            return dt.datetime(2000, 1, 1, tzinfo=tz)
    monkeypatch.setattr(H, "datetime", Fixed)
    a, b = tmp_path / "mem.h5", tmp_path / "disk.h5"
    write_signals(a, {"responses": th})
    old = H.IN_MEMORY_BYTES
    try:
        H.IN_MEMORY_BYTES = 0                 # the in-place path
        write_signals(b, {"responses": th})
    finally:
        H.IN_MEMORY_BYTES = old
    assert a.read_bytes() == b.read_bytes()
    np.testing.assert_array_equal(read_signals(a)["responses"].data, th.data)


# -- warnings that leaked ------------------------------------------------------------------
def test_compare_figures_with_one_drive_per_run_warn_nothing(tmp_path):
    """``rpc compare --max-iter 1``: no run has a contraction to plot; the figure says so
    instead of an empty legend (matplotlib's "No artists with labels" UserWarning)."""
    from rpc.campaigns._compare_report import _figures

    res = SimpleNamespace(tasks=[], results=[
        {"contraction_per_iteration": [], "controller": "nlc", "speed": "72kmh", "method": "classic"}])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        figs = _figures(res, tmp_path)
    assert (tmp_path / figs["_all"][0]).stat().st_size > 0


def _rpc3_with_scale(tmp_path, text: str) -> Path:
    raw = bytearray(RPC3_SAMPLE.read_bytes())
    i = raw.index(b"SCALE.CHAN_1\x00")            # 32-byte key, 48-byte value
    raw[i + 32:i + 80] = text.encode().ljust(48, b"\x00")
    p = tmp_path / "scaled.rsp"
    p.write_bytes(bytes(raw))
    return p


def test_rpc3_scale_that_overflows_is_one_line(tmp_path):
    """SCALE.CHAN_1 = 1e308: counts x SCALE overflow float64; refused in one line naming the
    SCALE, without numpy's RuntimeWarning."""
    p = _rpc3_with_scale(tmp_path, "1e308")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = CliRunner().invoke(_main(), ["validate", str(p)])
    assert res.exit_code == 1, res.output
    assert "SCALE.CHAN_1=1e308" in res.output and "non-finite" in res.output
    assert len([ln for ln in res.output.splitlines() if ln.strip()]) == 1, res.output
    assert not [w for w in caught if issubclass(w.category, RuntimeWarning)], [str(w.message) for w in caught]
    # a large scale whose values stay finite is still read (no number changes on valid input)
    from rpc.io import read_rpc3

    ok = read_rpc3(_rpc3_with_scale(tmp_path, "1e300"))
    assert np.isfinite(ok.data).all()


@pytest.mark.slow
def test_external_identify_zero_response_leaks_no_runtime_warning(tmp_path):
    """External identify with a response of zeros (a dead DAQ): whatever the command decides
    (another case of issue 25 refuses it), numpy's RuntimeWarning does not leak to stderr."""
    from plant.channels import SPINDLE_CHANNELS
    from plant.signals import TimeHistory
    from rpc.io import read_rpc3, write_timehistory_any

    ext = tmp_path / "ext"
    args = [sys.executable, "-c", "import sys; from rpc.cli import main; sys.exit(main())", "identify", "--external", str(ext), "--realisations", "2",
            "--periods", "2", "--no-plots", "-o", str(tmp_path / "frf.h5")]
    r = subprocess.run(args, capture_output=True, text=True, timeout=600)
    assert r.returncode == 5, r.stderr
    d = read_rpc3(ext / "excitation.drv")
    write_timehistory_any(ext / "excitation_response.h5",
                          TimeHistory(np.zeros((4, d.n_samples)), d.fs, SPINDLE_CHANNELS, ("m/s^2",) * 4))
    r = subprocess.run(args, capture_output=True, text=True, timeout=600)
    assert "RuntimeWarning" not in r.stderr and "Traceback" not in r.stderr, r.stderr


# -- "internal error" instead of a message -----------------------------------------------------
def test_iri_segment_below_a_few_samples_is_one_line():
    from rpc.cli._road import iri_cmd

    res = CliRunner().invoke(iri_cmd, [str(SOREL), "--segment", "1e-9m"])
    assert res.exit_code == 1, res.output
    assert "internal error" not in res.output and "ZeroDivision" not in res.output
    assert "shorter than 4 profile samples" in res.output and "at least 1 m" in res.output
    assert len([ln for ln in res.output.splitlines() if ln.strip()]) == 1
    ok = CliRunner().invoke(iri_cmd, [str(SOREL), "--segment", "1m", "--json"])   # 4 samples of 0.25 m
    assert ok.exit_code == 0, ok.output


@pytest.mark.parametrize("address, text", [
    ("garbage", "not HOST:PORT"),
    ("http://127.0.0.1:8787", "scheme 'http'"),
    ("tcp://scheduler-host", "not HOST:PORT"),
    ("tcp://127.0.0.1:0", "not HOST:PORT"),
    ("tcp://127.0.0.1:99999", "not HOST:PORT"),
])
def test_study_malformed_scheduler_is_one_line_and_makes_nothing(tmp_path, address, text):
    out = tmp_path / "study_out"
    res = CliRunner().invoke(_main(), ["study", str(EXAMPLE_STUDY), "--scheduler", address, "-o", str(out)])
    assert res.exit_code == 1, res.output
    assert "internal error" not in res.output
    assert text in res.output and "rpc: error: --scheduler" in res.output
    assert [ln for ln in res.output.splitlines() if ln.startswith("rpc: error")] \
        == [ln for ln in res.output.splitlines() if ln.strip()][-1:]
    assert not out.exists() and not (tmp_path / "study_out.lock").exists()


def test_study_unreachable_scheduler_leaves_no_empty_folder(tmp_path):
    """A well-formed address where no scheduler listens: one line after the connect timeout,
    and the output folder this command made is not left behind empty."""
    with socket.socket() as s:            # a free port, closed again: nothing listens there
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    out = tmp_path / "study_out"
    res = CliRunner().invoke(_main(), ["study", str(EXAMPLE_STUDY), "--scheduler", f"tcp://127.0.0.1:{port}",
                                       "-o", str(out)])
    assert res.exit_code == 1, res.output
    assert "cannot connect to the Dask scheduler" in res.output
    assert not out.exists()


def test_scheduler_address_accepted_forms():
    from rpc.campaigns.study._cluster import check_scheduler_address

    assert check_scheduler_address("tcp://10.0.0.5:8786") == "tcp://10.0.0.5:8786"
    assert check_scheduler_address("TLS://sched:8786") == "tls://sched:8786"
    assert check_scheduler_address("sched:8786") == "tcp://sched:8786"


def test_specimen_binary_file_is_one_line(tmp_path):
    binary = tmp_path / "bus.toml"
    binary.write_bytes(bytes(range(256)) * 8)
    out = tmp_path / "run.h5"
    res = CliRunner().invoke(_main(), ["iterate", "--method", "improved", "--specimen", str(binary),
                                       "--rig", "ideal", "--max-iter", "1", "-o", str(out)])
    assert res.exit_code == 1, res.output
    assert "internal error" not in res.output and "UnicodeDecodeError" not in res.output
    assert "not a text file" in res.output and str(binary) in res.output
    assert not out.exists()


# -- the study's local Dask cluster: no HTTP server, TLS with its own certificate ---------------
def _listening_ports() -> list[int]:
    import psutil

    me = psutil.Process()
    ports = set()
    for p in [me] + me.children(recursive=True):
        try:
            conns = p.net_connections(kind="inet")
        except (psutil.NoSuchProcess, psutil.AccessDenied):
            continue
        ports |= {c.laddr.port for c in conns if c.status == psutil.CONN_LISTEN}
    return sorted(ports)


def _answers_http(port: int) -> bool:
    with socket.create_connection(("127.0.0.1", port), timeout=5) as s:
        s.settimeout(5)
        s.sendall(b"GET /json/identity.json HTTP/1.0\r\nHost: 127.0.0.1\r\n\r\n")
        try:
            return s.recv(16).startswith(b"HTTP/")
        except OSError:
            return False


def _dask_identity(address: str, security) -> dict | None:
    """What a Dask server at ``address`` answers to ``identity`` (any Dask server runs it,
    and a client that gets it can send any other message), or None when it refuses the
    connection; 15 s at most."""
    import asyncio

    from distributed.comm import connect

    async def ask():
        args = security.get_connection_args("client") if security is not None else {}
        comm = await connect(address, timeout=5, **args)
        try:
            await comm.write({"op": "identity", "reply": True})
            return await comm.read()
        finally:
            await comm.close()

    try:
        reply = asyncio.run(asyncio.wait_for(ask(), 15))
    except Exception:  # noqa: BLE001 - refused or closed: Dask's comm errors vary
        return None
    return reply if isinstance(reply, dict) else None


@pytest.mark.slow
def test_study_local_cluster_has_no_http_server_and_refuses_strangers(tmp_path, monkeypatch):
    """The local cluster ``rpc study`` starts (run_study with one worker, its points replaced by
    these checks): no process of it listens for HTTP (Dask's dashboard server, whose
    /json/identity.json gave the scheduler's address to another local process), and neither a
    plain tcp:// client nor a tls:// client with another certificate can connect to any of its
    ports; the study's own client submits work."""
    from distributed.security import Security

    import rpc.campaigns.study._run as run
    from rpc.campaigns.study import load_study

    before = set(_listening_ports())
    seen = {}

    def inspect(client, todo, *a, **k):
        seen["own"] = client.submit(pow, 2, 5).result(timeout=60)
        seen["address"] = client.scheduler.address
        ports = [p for p in _listening_ports() if p not in before]
        seen["ports"] = ports
        seen["http"] = [p for p in ports if _answers_http(p)]
        stranger = Security.temporary()
        seen["accepted"] = [address for port in ports
                            for address, security in ((f"tcp://127.0.0.1:{port}", None),
                                                      (f"tls://127.0.0.1:{port}", stranger))
                            if _dask_identity(address, security) is not None]
        return [], []
    monkeypatch.setattr(run, "warm_kernels", lambda: None)
    monkeypatch.setattr(run, "check_worker_versions", lambda client: "x")
    monkeypatch.setattr(run, "_run_on", inspect)
    run.run_study(load_study(EXAMPLE_STUDY), tmp_path / "out", n_workers=1)
    assert seen["own"] == 32
    assert len(seen["ports"]) >= 3, seen          # scheduler, nanny, worker
    assert 8787 not in seen["ports"] and not seen["http"], seen
    assert not seen["accepted"], seen
    assert seen["address"].startswith("tls://127.0.0.1:"), seen


def test_run_study_starts_the_secured_cluster(tmp_path, monkeypatch):
    """run_study's local cluster is :func:`start_local_cluster` (no LocalCluster with an HTTP
    server, no plain tcp)."""
    import rpc.campaigns.study._cluster as cl
    import rpc.campaigns.study._run as run
    from rpc.campaigns.study import StudyError, load_study

    called = []

    def fake(n, **kw):
        called.append(n)
        raise StudyError("sentinel: the secured cluster")
    monkeypatch.setattr(cl, "start_local_cluster", fake)
    monkeypatch.setattr(run, "warm_kernels", lambda: None)
    with pytest.raises(StudyError, match="sentinel"):
        run.run_study(load_study(EXAMPLE_STUDY), tmp_path / "out", n_workers=1)
    assert called == [1]
