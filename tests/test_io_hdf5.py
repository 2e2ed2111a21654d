"""HDF5 schema v1: round trips, schema attributes, atomic writes and every refusal.

Every test that writes a file calls ``validate`` on it (contract in DESIGN.md §5).
HDF5 stores float64/complex128 losslessly, so round trips compare exactly.
"""

from __future__ import annotations

import json
import re
from datetime import datetime, timezone

import h5py
import numpy as np
import pytest

import rpc
from rpc.io import hdf5
from rpc.io.errors import FileFormatError, OutputExistsError, SchemaError, SignalDataError
from rpc.io.hdf5 import (
    FRFData,
    frf_from_fields,
    check,
    file_info,
    read_frf,
    read_run,
    read_signals,
    read_timehistory,
    validate,
    write_frf,
    write_run,
    write_signals,
)
from plant.signals import TimeHistory


def make_th(rng: np.random.Generator, n_ch: int = 3, n: int = 500, fs: float = 512.0,
            prefix: str = "ch", unit: str = "m/s^2", t0: float = 0.0, **meta) -> TimeHistory:
    return TimeHistory(rng.standard_normal((n_ch, n)), fs,
                       tuple(f"{prefix}{i}" for i in range(n_ch)), (unit,) * n_ch, t0, meta)


def make_frf(rng: np.random.Generator, n_out: int = 4, n_in: int = 2, n_freq: int = 33,
             extras: bool = True) -> FRFData:   # FRFData is identification.FrequencyResponse
    H = rng.standard_normal((n_out, n_in, n_freq)) + 1j * rng.standard_normal((n_out, n_in, n_freq))
    ex = {}
    if extras:
        ex = {"coherence": rng.uniform(0, 1, (n_out, n_in, n_freq)),
              "multiple_coherence": rng.uniform(0, 1, (n_out, n_freq)),
              "noise_var": rng.uniform(0, 1e-3, (n_out, n_in, n_freq)),
              "distortion_var": rng.uniform(0, 1e-3, (n_out, n_in, n_freq))}
    return frf_from_fields(freq=np.linspace(0.0, 50.0, n_freq), H=H,
                   input_names=tuple(f"drive_{i}" for i in range(n_in)),
                   output_names=tuple(f"resp_{i}" for i in range(n_out)),
                   input_units=("m",) * n_in, output_units=("m/s^2",) * n_out,
                   extras=ex, meta={"estimator": "H1", "n_avg": 16})


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20240501)


@pytest.fixture
def th_file(tmp_path, rng):
    """A valid two-group time-history file and its signals."""
    sigs = {"responses": make_th(rng, 4, 300, 1000.0, "spindle_", t0=0.5, road="IRI170"),
            "wheel_inputs": make_th(rng, 4, 300, 1000.0, "wheel_", unit="m")}
    path = tmp_path / "road.h5"
    write_signals(path, sigs, meta={"speed_mph": 35})
    assert validate(path) == []
    return path, sigs


# ---------------------------------------------------------------------------
# time histories
# ---------------------------------------------------------------------------
def test_signals_round_trip_exact(tmp_path, rng):
    meta = {"road": "IRI170", "speed": 15.6, "count": 3, "ok": True, "nested": {"a": [1, 2.5, "x"]},
            "np_scalar": np.float64(2.0), "np_array": np.arange(3)}
    sigs = {"responses": make_th(rng, 4, 1000, 2048.0, t0=1.25, **meta),
            "wheel_inputs": make_th(rng, 2, 1000, 2048.0, "w", "m")}
    path = write_signals(tmp_path / "a.h5", sigs, meta={"campaign": "c1", "beta": 0.5})
    assert validate(path) == []
    back = read_signals(path)
    assert list(back) == ["responses", "wheel_inputs"]
    for name, th in sigs.items():
        got = back[name]
        np.testing.assert_array_equal(got.data, th.data)  # float64 is stored losslessly
        assert got.fs == th.fs and got.t0 == th.t0
        assert got.names == th.names and got.units == th.units
    assert back["responses"].meta["nested"] == {"a": [1, 2.5, "x"]}
    assert back["responses"].meta["np_array"] == [0, 1, 2]
    assert file_info(path)["meta"] == {"campaign": "c1", "beta": 0.5}


def test_root_attributes(th_file):
    path, _ = th_file
    with h5py.File(path, "r") as f:
        a = f.attrs
        assert a["format"] == "rpc-toolkit"
        assert int(a["format_version"]) == 1
        assert a["creator"] == f"rpc-toolkit {rpc.__version__}"
        created = datetime.fromisoformat(a["created"])
        assert created.utcoffset() == timezone.utc.utcoffset(None)
        assert abs((datetime.now(timezone.utc) - created).total_seconds()) < 3600
        assert a["content"] == "time_history"
        g = f["responses"]
        assert g["data"].dtype == np.float64 and g["data"].shape == (4, 300)
        assert g.attrs["fs"] == 1000.0 and g.attrs["t0"] == 0.5
        assert list(g.attrs["channel_names"]) == [f"spindle_{i}" for i in range(4)]
        assert json.loads(g.attrs["meta_json"]) == {"road": "IRI170"}


def test_read_timehistory_group_choice(tmp_path, rng, th_file):
    path, sigs = th_file
    assert read_timehistory(path).names == sigs["responses"].names  # 'responses' preferred
    assert read_timehistory(path, "wheel_inputs").names == sigs["wheel_inputs"].names
    with pytest.raises(SchemaError, match=r"no signal group 'drives'; groups: responses, wheel_inputs"):
        read_timehistory(path, "drives")
    single = write_signals(tmp_path / "one.h5", {"drive": make_th(rng)})
    assert validate(single) == []
    assert read_timehistory(single).names == ("ch0", "ch1", "ch2")
    two = write_signals(tmp_path / "two.h5", {"a": make_th(rng), "b": make_th(rng)})
    assert validate(two) == []
    with pytest.raises(SchemaError, match=r"2 signal groups and none called 'responses'; choose one of: a, b"):
        read_timehistory(two)


def test_refuses_overwrite_without_force(th_file, rng):
    path, _ = th_file
    before = path.read_bytes()
    with pytest.raises(OutputExistsError, match=r"road\.h5: file exists; refusing to overwrite"):
        write_signals(path, {"responses": make_th(rng)})
    assert path.read_bytes() == before
    write_signals(path, {"other": make_th(rng)}, force=True)
    assert validate(path) == []
    assert list(read_signals(path)) == ["other"]
    assert isinstance(OutputExistsError(path), FileExistsError)


def test_failed_write_leaves_target_and_no_temp(th_file, rng, monkeypatch):
    path, _ = th_file
    before = path.read_bytes()

    def boom(*args, **kwargs):
        raise RuntimeError("disk full (simulated)")

    monkeypatch.setattr(hdf5, "_write_signal_group", boom)
    with pytest.raises(RuntimeError, match="simulated"):
        write_signals(path, {"responses": make_th(rng)}, force=True)
    assert path.read_bytes() == before
    assert sorted(p.name for p in path.parent.iterdir()) == ["road.h5"]
    assert validate(path) == []


@pytest.mark.parametrize("mutate, match", [
    (lambda d, u: (np.where(np.arange(d.size).reshape(d.shape) == 5, np.nan, d), u),
     r"/responses: channel 'ch0' has a non-finite value \(nan\) at sample 5 \(t = 0\.00976562 s\)"),
    (lambda d, u: (d, ("m", "", "m")), r"channel 'ch1' has no unit"),
    (lambda d, u: (d[:, :0], u), r"zero-length signal"),
])
def test_write_refuses_bad_signal(tmp_path, rng, mutate, match):
    th = make_th(rng, unit="m")
    data, units = th.data.copy(), th.units
    data, units = mutate(data, units)
    bad = TimeHistory(data, th.fs, th.names, units)
    path = tmp_path / "bad.h5"
    with pytest.raises(SignalDataError, match=match):
        write_signals(path, {"responses": bad})
    assert not path.exists() and list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("kwargs, match", [
    ({"signals": {}}, r"nothing to write"),
    ({"signals": {"bad/name": None}}, r"signal group name 'bad/name' is not allowed"),
    ({"signals": {"x": np.zeros((2, 3))}}, r"signal 'x' is a ndarray, expected TimeHistory"),
    ({"meta": {"f": object()}}, r"/: meta cannot be stored as JSON"),
    ({"meta": {"v": float("nan")}}, r"meta cannot be stored as JSON .*Out of range float"),
])
def test_write_refuses_bad_arguments(tmp_path, rng, kwargs, match):
    args = {"signals": {"responses": make_th(rng)}, "meta": None, **kwargs}
    with pytest.raises(SchemaError, match=match):
        write_signals(tmp_path / "x.h5", args["signals"], meta=args["meta"])
    assert list(tmp_path.iterdir()) == []


# ---------------------------------------------------------------------------
# validation of damaged files
# ---------------------------------------------------------------------------
def _set_attr(obj, key, value):
    obj.attrs[key] = value


CORRUPTIONS = [
    (lambda f: _set_attr(f, "format", "other"), r"/: attribute 'format' must be 'rpc-toolkit'"),
    (lambda f: _set_attr(f, "format_version", 2), r"format_version 2 is newer than this reader"),
    (lambda f: _set_attr(f, "format_version", "one"), r"format_version must be an integer"),
    (lambda f: f.attrs.__delitem__("created"), r"missing string attribute 'created'"),
    (lambda f: _set_attr(f, "created", "yesterday"), r"created='yesterday' is not an ISO 8601 time"),
    (lambda f: f.attrs.__delitem__("creator"), r"missing string attribute 'creator'"),
    (lambda f: _set_attr(f, "content", "movie"), r"content='movie' must be one of"),
    (lambda f: _set_attr(f["responses"], "fs", -1.0), r"/responses: fs=.*-1\.0.* must be a finite number > 0"),
    (lambda f: f["responses"].attrs.__delitem__("fs"), r"/responses: missing attribute 'fs'"),
    (lambda f: _set_attr(f["responses"], "t0", np.inf), r"/responses: t0=.* must be a finite"),
    (lambda f: f["responses"].attrs.create("units", np.array(["m"], dtype=object),
                                           dtype=h5py.string_dtype()),
     r"/responses: 'units' has 1 entries for 4 channels"),
    (lambda f: f["responses"].attrs.create("channel_names", np.array(["a", "a", "b", "c"], dtype=object),
                                           dtype=h5py.string_dtype()),
     r"'channel_names' has duplicates \['a'\]"),
    (lambda f: f["responses"].attrs.create("units", np.array(["m", "", "m", "m"], dtype=object),
                                           dtype=h5py.string_dtype()),
     r"'units' entry 1 is empty"),
    (lambda f: f["responses"]["data"].__setitem__((2, 7), np.nan),
     r"/responses/data: non-finite value at index \(2, 7\)"),
    (lambda f: (f["responses"].__delitem__("data"),
                f["responses"].create_dataset("data", data=np.zeros((4, 3), np.float32))),
     r"/responses/data: dtype must be float64"),
    (lambda f: (f["responses"].__delitem__("data"), f["responses"].create_dataset("data", data=np.zeros(4))),
     r"/responses/data: must be 2-D"),
    (lambda f: (f["responses"].__delitem__("data"),
                f["responses"].create_dataset("data", data=np.zeros((4, 0)))),
     r"/responses/data: zero-length signal"),
    (lambda f: f["responses"].create_dataset("extra", data=[1.0]), r"/responses: unexpected members \['extra'\]"),
    (lambda f: _set_attr(f["responses"], "meta_json", "{not json"), r"'meta_json' is not valid JSON"),
    (lambda f: _set_attr(f["responses"], "kind", "frf"), r"attribute 'kind' must be 'time_history'"),
    (lambda f: f.create_dataset("stray", data=[1.0]), r"/stray: expected a signal group, found a dataset"),
]


@pytest.mark.parametrize("corrupt, match", CORRUPTIONS)
def test_validate_and_readers_refuse_damaged_file(th_file, corrupt, match):
    path, _ = th_file
    with h5py.File(path, "r+") as f:
        corrupt(f)
    problems = validate(path)
    assert problems and any(re.search(match, p) for p in problems), problems
    with pytest.raises(SchemaError, match=match) as info:
        check(path)
    msg = str(info.value)
    assert msg.startswith(f"{path}: ") and "\n" not in msg
    with pytest.raises(SchemaError):
        read_signals(path)


def test_validate_lists_every_problem(th_file):
    path, _ = th_file
    with h5py.File(path, "r+") as f:
        f["responses"].attrs["fs"] = 0.0
        f["wheel_inputs"].attrs["t0"] = np.nan
    problems = validate(path)
    assert len(problems) == 2
    assert problems[0].startswith("/responses: fs=") and problems[1].startswith("/wheel_inputs: t0=")


@pytest.mark.parametrize("content, match", [
    (b"", r"empty file \(0 bytes\)"),
    (b"time,a\n[s],[m]\n0,1\n", r"not a readable HDF5 file"),
])
def test_not_hdf5(tmp_path, content, match):
    path = tmp_path / "x.h5"
    path.write_bytes(content)
    assert len(validate(path)) == 1
    with pytest.raises(SchemaError, match=match):
        check(path)
    with pytest.raises(FileFormatError, match=match):
        read_timehistory(path)


def test_missing_file(tmp_path):
    with pytest.raises(FileNotFoundError, match=r"nope\.h5: no such file"):
        read_signals(tmp_path / "nope.h5")
    assert validate(tmp_path / "nope.h5") == ["no such file"]
    assert validate(tmp_path) == ["is a directory, not a file"]


def test_foreign_hdf5_without_schema(tmp_path):
    path = tmp_path / "foreign.h5"
    with h5py.File(path, "w") as f:
        f["x"] = np.arange(3.0)
    assert validate(path) == ["/: attribute 'format' must be 'rpc-toolkit', got None (not an rpc-toolkit file?)"]


# ---------------------------------------------------------------------------
# FRFs
# ---------------------------------------------------------------------------
def test_frf_round_trip(tmp_path, rng):
    frf = make_frf(rng)
    path = write_frf(tmp_path / "frf.h5", frf)
    assert validate(path) == []
    back = read_frf(path)
    np.testing.assert_array_equal(back.freq, frf.freq)
    np.testing.assert_array_equal(back.H, frf.H)  # complex128, lossless
    assert back.H.dtype == np.complex128
    assert sorted(back.extras) == sorted(frf.extras)
    for k, v in frf.extras.items():
        np.testing.assert_array_equal(back.extras[k], v)
    assert (back.input_names, back.output_names) == (frf.input_names, frf.output_names)
    assert (back.input_units, back.output_units) == (frf.input_units, frf.output_units)
    assert back.meta == {"estimator": "H1", "n_avg": 16}
    assert (back.n_out, back.n_in, back.n_freq) == (4, 2, 33)
    info = file_info(path)
    assert info["content"] == "frf" and info["objects"][0]["n_freq"] == 33


def test_frf_keyword_form_and_no_extras(tmp_path, rng):
    frf = make_frf(rng, 2, 2, 5, extras=False)
    path = write_frf(tmp_path / "k.h5", freq=frf.freq, H=frf.H, input_names=frf.input_names,
                     output_names=frf.output_names, input_units=frf.input_units,
                     output_units=frf.output_units)
    assert validate(path) == []
    assert read_frf(path).extras == {}
    as_dict = {k: getattr(frf, k) for k in ("freq", "H", "input_names", "output_names",
                                            "input_units", "output_units")}
    path2 = write_frf(tmp_path / "d.h5", as_dict)
    assert validate(path2) == []
    np.testing.assert_array_equal(read_frf(path2).H, frf.H)
    with pytest.raises(TypeError, match="not both"):
        write_frf(tmp_path / "k2.h5", frf, freq=frf.freq)
    with pytest.raises(SchemaError, match=r"cannot build FRF: .*missing"):
        write_frf(tmp_path / "k3.h5", freq=frf.freq)


@pytest.mark.parametrize("change, match", [
    ({"H": np.zeros((2, 2, 4), complex)}, r"H has 4 frequency lines but freq has 5"),
    ({"H": np.zeros((2, 5), complex)}, r"H must be \(n_out, n_in, n_freq\)"),
    ({"freq": np.zeros((5, 1))}, r"freq must be 1-D"),
    ({"input_names": ("a",)}, r"input_names has 1 entries, H shape \(2, 2, 5\) needs 2"),
    ({"extras": {"H2": np.zeros((2, 2, 5))}}, r"unknown FRF extra 'H2'"),
    ({"extras": {"coherence": np.zeros((2, 5))}}, r"'coherence' has shape \(2, 5\), expected \(2, 2, 5\)"),
    ({"extras": {"noise_var": np.zeros((2, 2, 5), complex)}}, r"'noise_var' must be real"),
])
def test_frfdata_refuses_inconsistent(rng, change, match):
    frf = make_frf(rng, 2, 2, 5, extras=False)
    fields = {k: getattr(frf, k) for k in ("freq", "H", "input_names", "output_names",
                                           "input_units", "output_units", "extras")}
    fields.update(change)
    with pytest.raises(ValueError, match=match):
        frf_from_fields(**fields)


def test_write_frf_refuses_bad_values(tmp_path, rng):
    frf = make_frf(rng, 2, 2, 5)
    H = frf.H.copy()
    H[0, 1, 3] = np.nan
    bad = frf_from_fields(frf.freq, H, frf.input_names, frf.output_names, frf.input_units, frf.output_units)
    with pytest.raises(SchemaError, match=r"/frf: H holds non-finite values"):
        write_frf(tmp_path / "a.h5", bad)
    coh = dict(frf.extras, coherence=np.full((2, 2, 5), 1.5))
    bad = frf_from_fields(frf.freq, frf.H, frf.input_names, frf.output_names, frf.input_units,
                          frf.output_units, coh)
    with pytest.raises(SchemaError, match=r"/frf/coherence: values must lie in \[0, 1\]"):
        write_frf(tmp_path / "b.h5", bad)
    # a FrequencyResponse cannot hold decreasing lines: the file fields are refused by write_frf
    bad = dict(freq=frf.freq[::-1], H=frf.H, input_names=frf.input_names, output_names=frf.output_names,
               input_units=frf.input_units, output_units=frf.output_units)
    with pytest.raises(SchemaError, match=r"/frf/freq: must be >= 0 and strictly increasing"):
        write_frf(tmp_path / "c.h5", **bad)
    bad = frf_from_fields(frf.freq, frf.H, frf.input_names, frf.output_names, ("m", ""), frf.output_units)
    with pytest.raises(SchemaError, match=r"input_units has an empty entry"):
        write_frf(tmp_path / "d.h5", bad)
    assert list(tmp_path.iterdir()) == []


def test_frf_damaged(tmp_path, rng):
    path = write_frf(tmp_path / "f.h5", make_frf(rng, 2, 2, 5))
    assert validate(path) == []
    with h5py.File(path, "r+") as f:
        f["frf"]["noise_var"][0, 0, 0] = -1.0
        f["frf"].create_dataset("Hv", data=np.zeros(3))
    problems = validate(path)
    assert "/frf/Hv: unknown member" in problems[0]
    assert "/frf/noise_var: variances must be >= 0" in problems[1]


def test_content_mismatch(tmp_path, rng, th_file):
    path, _ = th_file
    with pytest.raises(SchemaError, match=r"content is 'time_history', expected 'frf'"):
        read_frf(path)
    with pytest.raises(SchemaError, match=r"content is 'time_history', expected 'iteration_run'"):
        read_run(path)
    fpath = write_frf(tmp_path / "f.h5", make_frf(rng))
    assert validate(fpath) == []
    with pytest.raises(SchemaError, match=r"content is 'frf', expected 'time_history' or 'iteration_run'"):
        read_timehistory(fpath)


# ---------------------------------------------------------------------------
# iteration runs
# ---------------------------------------------------------------------------
def test_run_round_trip(tmp_path, rng):
    arrays = {"rms_error_pct": np.array([[40.0, 38.0], [12.0, 11.5], [np.nan, 4.0]]),
              "iterations": np.arange(3), "converged": np.array([False, True]),
              "contraction": np.complex128(0.3 + 0.1j), "H_used": make_frf(rng, 2, 2, 4).H}
    signals = {"target": make_th(rng, 2, 200, 500.0, "resp_"),
               "drive_final": make_th(rng, 2, 200, 500.0, "drive_", "m", note="k=2")}
    meta = {"controller": "NLC", "beta": 0.5, "band_hz": [0.5, 50.0]}
    path = write_run(tmp_path / "run.h5", arrays, signals, meta)
    assert validate(path) == []
    run = read_run(path)
    assert run.meta == meta
    assert list(run.arrays) == sorted(arrays) or set(run.arrays) == set(arrays)
    for k, v in arrays.items():
        np.testing.assert_array_equal(run.arrays[k], v)  # NaN == NaN in assert_array_equal
        assert run.arrays[k].dtype == np.asarray(v).dtype
    for k, th in signals.items():
        np.testing.assert_array_equal(run.signals[k].data, th.data)
    assert run.signals["drive_final"].meta == {"note": "k=2"}
    assert list(read_signals(path)) == ["target", "drive_final"]  # signals of a run are readable too
    kinds = [o["kind"] for o in file_info(path)["objects"]]
    assert kinds.count("array") == 5 and kinds.count("time_history") == 2


def test_run_empty_and_refusals(tmp_path, rng):
    path = write_run(tmp_path / "empty.h5")
    assert validate(path) == []
    assert read_run(path).arrays == {} and read_run(path).signals == {}
    with pytest.raises(SchemaError, match=r"array 'names' has non-numeric dtype <U1"):
        write_run(tmp_path / "x.h5", {"names": np.array(["a", "b"])})
    with pytest.raises(SchemaError, match=r"array name '' is not allowed"):
        write_run(tmp_path / "x.h5", {"": np.zeros(2)})
    th = make_th(rng)
    bad = TimeHistory(np.full((3, 4), np.inf), th.fs, th.names, th.units)
    with pytest.raises(SignalDataError, match=r"/signals/drive: channel 'ch0' has a non-finite value"):
        write_run(tmp_path / "x.h5", signals={"drive": bad})
    assert not (tmp_path / "x.h5").exists()
    with h5py.File(path, "r+") as f:
        del f["signals"]
    assert validate(path) == ["/signals: missing group"]
