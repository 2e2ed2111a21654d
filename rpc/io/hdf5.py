"""HDF5 files, schema v1: time histories, FRFs and iteration runs.

The schema is written down in ``docs/file-formats.md`` (section "HDF5 schema
v1"); this module is its reference implementation and :func:`validate` its
checker.  In short::

    /                       attrs: format="rpc-toolkit", format_version=1,
                                   creator="rpc-toolkit <version>", created=<ISO 8601 UTC>,
                                   content="time_history" | "frf" | "iteration_run",
                                   meta_json=<JSON object>
    content "time_history":
    /<name>                 signal group (one or more, e.g. /responses, /wheel_inputs)
    content "frf":
    /frf                    FRF group
    content "iteration_run":
    /arrays/<name>          numeric datasets of any shape
    /signals/<name>         signal groups

    signal group            attrs: kind="time_history", fs [Hz], t0 [s],
                                   channel_names, units (string arrays, n_channels),
                                   meta_json
                            dataset data: float64 (n_channels, n_samples)
    FRF group               attrs: kind="frf", input_names, output_names,
                                   input_units, output_units, meta_json
                            datasets freq: float64 (n_freq,) [Hz];
                                     H: complex128 (n_out, n_in, n_freq);
                                     optional float64 coherence, noise_var,
                                     distortion_var (n_out, n_in, n_freq),
                                     multiple_coherence (n_out, n_freq)

Writers go through a temporary file in the target folder that is validated
before it is atomically moved onto the target, and never overwrite an
existing file unless ``force=True``.  Readers validate the whole file first
and refuse it with the first problem found.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import os
import re
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Literal, Mapping

import h5py
import numpy as np

from .. import __version__
from identification import FrequencyResponse
from plant.signals import TimeHistory
from ._atomic import atomic_output
from ._checks import check_input_file, check_read_memory, check_signal, make_timehistory
from .errors import FileFormatError, PathLike, SchemaError

__all__ = [
    "FORMAT_NAME",
    "FORMAT_VERSION",
    "CONTENT_KINDS",
    "FRF_EXTRAS",
    "FRFData",
    "frf_from_fields",
    "RunData",
    "write_signals",
    "read_signals",
    "read_timehistory",
    "read_signal_file",
    "write_frf",
    "read_frf",
    "write_run",
    "read_run",
    "validate",
    "check",
    "file_info",
    "RUN_SHA256_ATTR",
    "run_sha256",
]

FORMAT_NAME = "rpc-toolkit"
"""Value of the root attribute ``format``."""
FORMAT_VERSION = 1
"""Schema version written by this module and the newest one it reads."""
CONTENT_KINDS = ("time_history", "frf", "iteration_run")
"""Allowed values of the root attribute ``content``."""
Content = Literal["time_history", "frf", "iteration_run"]

FRF_EXTRAS: dict[str, tuple[str, ...]] = {
    "coherence": ("n_out", "n_in", "n_freq"),
    "multiple_coherence": ("n_out", "n_freq"),
    "noise_var": ("n_out", "n_in", "n_freq"),
    "distortion_var": ("n_out", "n_in", "n_freq"),
}
"""Optional FRF arrays (float64) and their shapes; other names are refused."""

RUN_SHA256_ATTR = "content_sha256"
"""Root attribute of an ``iteration_run`` file: the SHA-256 of its content (:func:`run_sha256`),
written by :func:`write_run` and checked by :func:`validate` and every reader."""
_SHA256_RE = re.compile(r"^[0-9a-f]{64}$")

_NAME_RE = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_.\-]*$")
_COHERENCE_SLACK = 1e-9  # rounding in an estimator may put coherence a hair above 1


# ---------------------------------------------------------------------------
# result objects
# ---------------------------------------------------------------------------
FRFData = FrequencyResponse
"""The FRF type of files and code is :class:`identification.FrequencyResponse`; ``FRFData`` is
kept as another name for it."""


def _estimation_meta(meta: Mapping[str, Any]) -> tuple[str, int | None]:
    """``estimator`` and ``n_realisations`` as a file's metadata holds them (top level, as
    :func:`rpc.identify.write_identification` and :func:`write_frf` write them; else the
    identification's ``estimation`` record)."""
    est = meta.get("estimation")
    est = est if isinstance(est, Mapping) else {}
    n_real = meta.get("n_realisations") or est.get("n_realisations")
    return str(meta.get("estimator", est.get("estimator", "H1"))), (None if n_real is None else int(n_real))


def frf_from_fields(freq: Any, H: Any, input_names: Any, output_names: Any, input_units: Any,
                    output_units: Any, extras: Mapping[str, Any] | None = None,
                    meta: Mapping[str, Any] | None = None) -> FrequencyResponse:
    """A :class:`~identification.FrequencyResponse` from the fields of an ``frf`` file.

    Parameters
    ----------
    freq : array, shape (n_freq,)
        Frequency lines in Hz, strictly increasing, >= 0.
    H : array, shape (n_out, n_in, n_freq), complex
        Frequency response, output units per input unit.
    input_names, output_names : sequence of str, lengths n_in and n_out
    input_units, output_units : sequence of str, lengths n_in and n_out
    extras : dict of str to array, optional
        Optional float arrays named in :data:`FRF_EXTRAS`: ``coherence``, ``noise_var``,
        ``distortion_var`` (n_out, n_in, n_freq) and ``multiple_coherence`` (n_out, n_freq).
    meta : dict, optional
        JSON-serialisable metadata; its ``estimator`` and ``n_realisations`` (or
        ``estimation.n_realisations``) become the response's fields.

    Raises
    ------
    ValueError
        If shapes or lengths are inconsistent, an extra is unknown or the lines are not
        increasing.
    """
    freq = np.asarray(freq, dtype=float)
    H = np.asarray(H, dtype=complex)
    if freq.ndim != 1:
        raise ValueError(f"freq must be 1-D (n_freq,), got shape {freq.shape}")
    if H.ndim != 3:
        raise ValueError(f"H must be (n_out, n_in, n_freq), got shape {H.shape}")
    n_out, n_in, n_freq = H.shape
    if n_freq != freq.size:
        raise ValueError(f"H has {n_freq} frequency lines but freq has {freq.size}")
    names = {"input_names": input_names, "output_names": output_names, "input_units": input_units,
             "output_units": output_units}
    sizes = {"input_names": n_in, "output_names": n_out, "input_units": n_in, "output_units": n_out}
    for name, n in sizes.items():
        value = tuple(str(v) for v in names[name])
        if len(value) != n:
            raise ValueError(f"{name} has {len(value)} entries, H shape {H.shape} needs {n}")
        names[name] = value
    dims = {"n_out": n_out, "n_in": n_in, "n_freq": n_freq}
    arrays: dict[str, np.ndarray] = {}
    for key, arr in dict(extras or {}).items():
        if key not in FRF_EXTRAS:
            raise ValueError(f"unknown FRF extra {key!r}; allowed: {', '.join(FRF_EXTRAS)}")
        arr = np.asarray(arr)
        if np.iscomplexobj(arr):
            raise ValueError(f"FRF extra {key!r} must be real, got {arr.dtype}")
        arr = arr.astype(float)
        want = tuple(dims[d] for d in FRF_EXTRAS[key])
        if arr.shape != want:
            raise ValueError(f"FRF extra {key!r} has shape {arr.shape}, expected {want} "
                             f"({', '.join(FRF_EXTRAS[key])})")
        arrays[key] = arr
    if freq.size == 0 or not np.all(np.isfinite(freq)) or freq[0] < 0 or np.any(np.diff(freq) <= 0):
        raise ValueError("/frf/freq: must be >= 0 and strictly increasing")   # as the file check says
    meta = dict(meta or {})
    estimator, n_real = _estimation_meta(meta)
    return FrequencyResponse(freq=freq, H=H, **names, **arrays, estimator=estimator,
                             n_realisations=n_real, meta=meta)


@dataclass(frozen=True)
class RunData:
    """Content of an ``iteration_run`` file.

    Parameters
    ----------
    arrays : dict of str to ndarray
        Numeric arrays of any shape (errors per iteration, drives, ...).
        Unlike signal data they may hold NaN (e.g. "not reached").
    signals : dict of str to TimeHistory
        Named time histories (target, drive, response, ...).
    meta : dict
        JSON-serialisable run metadata (controller, beta, ...).
    sha256 : str or None
        The file's stored SHA-256 of its content (:data:`RUN_SHA256_ATTR`), checked when read;
        None for a file written before run files carried one (its content is unchecked).
    skipped : tuple of str
        The arrays the file holds that were not read (:func:`read_run`'s ``skip_arrays``).
    """

    arrays: dict[str, np.ndarray] = field(default_factory=dict)
    signals: dict[str, TimeHistory] = field(default_factory=dict)
    meta: dict[str, Any] = field(default_factory=dict)
    sha256: str | None = None
    skipped: tuple[str, ...] = ()


# ---------------------------------------------------------------------------
# small helpers
# ---------------------------------------------------------------------------
def _json_default(obj: Any) -> Any:
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.floating):
        return float(obj)
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (Path, os.PathLike)):
        return os.fspath(obj)
    if isinstance(obj, (set, frozenset)):
        return sorted(obj)
    raise TypeError(f"{type(obj).__name__} is not JSON-serialisable")


def _dump_meta(path: PathLike, meta: Mapping[str, Any] | None, obj: str) -> str:
    try:
        return json.dumps(dict(meta or {}), default=_json_default, allow_nan=False)
    except (TypeError, ValueError) as exc:
        raise SchemaError(path, f"meta cannot be stored as JSON ({exc}); use str, int, float "
                          f"(finite), bool, None, lists and dicts", obj) from None


def _str_list(value: Any) -> list[str] | None:
    """Decode an attribute holding a 1-D array of strings; None if it is not one."""
    arr = np.asarray(value)
    if arr.ndim != 1:
        return None
    out = []
    for v in arr.tolist():
        if isinstance(v, bytes):
            v = v.decode("utf-8", errors="replace")
        if not isinstance(v, str):
            return None
        out.append(v)
    return out


def _attr_str(value: Any) -> str | None:
    if isinstance(value, bytes):
        return value.decode("utf-8", errors="replace")
    if isinstance(value, str):
        return value
    if isinstance(value, np.ndarray) and value.shape == () and value.dtype.kind in "OSU":
        return _attr_str(value.item())
    return None


def _attr_float(value: Any) -> float | None:
    arr = np.asarray(value)
    if arr.shape != () or arr.dtype.kind not in "iuf":
        return None
    return float(arr)


def _write_strings(obj: h5py.Group, name: str, values: tuple[str, ...] | list[str]) -> None:
    obj.attrs.create(name, np.array(list(values), dtype=object), dtype=h5py.string_dtype())


def _check_name(path: PathLike, name: str, what: str) -> None:
    if not isinstance(name, str) or not _NAME_RE.match(name):
        raise SchemaError(path, f"{what} name {name!r} is not allowed (letters, digits, '_', "
                          f"'.', '-'; not starting with '.' or '-')")


def _write_root(f: h5py.File, content: str, meta_json: str) -> None:
    f.attrs["format"] = FORMAT_NAME
    f.attrs["format_version"] = np.int64(FORMAT_VERSION)
    f.attrs["creator"] = f"rpc-toolkit {__version__}"
    f.attrs["created"] = datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")
    f.attrs["content"] = content
    f.attrs["meta_json"] = meta_json


def _write_signal_group(parent: h5py.Group, name: str, th: TimeHistory, meta_json: str) -> None:
    g = parent.create_group(name)
    g.attrs["kind"] = "time_history"
    g.attrs["fs"] = np.float64(th.fs)
    g.attrs["t0"] = np.float64(th.t0)
    _write_strings(g, "channel_names", th.names)
    _write_strings(g, "units", th.units)
    g.attrs["meta_json"] = meta_json
    g.create_dataset("data", data=np.ascontiguousarray(th.data, dtype=np.float64))


#: an HDF5 file up to this size is built in memory and written to disk in one plain write
#: (:func:`_writing`); a larger one is written in place after a check of the free space
IN_MEMORY_BYTES = 64 * 2**20


@contextlib.contextmanager
def _writing(tmp: Path, nbytes: float):
    """A new HDF5 file ``tmp`` (about ``nbytes`` of data) to write into; closed here, whatever
    happens.

    A full disk must end in one clean error: when HDF5 itself meets it (a dataset write, or the
    flush of its caches at the close), the file and the objects HDF5 still holds stay open, each
    prints an "Exception ignored ... Traceback" when it is garbage-collected, and the library
    may crash the interpreter at exit.  So the file is built in memory (HDF5's core driver,
    nothing on disk) and its image written with one plain write, whose failure is an ordinary
    :class:`OSError` naming the file (the bytes are those HDF5 writes to disk: same library,
    same layout).  A file above :data:`IN_MEMORY_BYTES` is written in place, once the folder
    is seen to have room for it.
    """
    if nbytes > IN_MEMORY_BYTES:
        _check_room(tmp, nbytes)
        with h5py.File(tmp, "w", track_order=True) as f:
            yield f
        return
    f = h5py.File(os.fspath(tmp), "w", track_order=True, driver="core", backing_store=False)
    try:
        yield f
        f.flush()
        image = f.id.get_file_image()
    finally:
        f.close()
    try:
        with open(tmp, "wb") as fh:
            fh.write(image)
    except OSError as exc:
        raise OSError(exc.errno, exc.strerror or str(exc), os.fspath(tmp)) from None


def _check_room(tmp: Path, nbytes: float) -> None:
    """Refuse (ENOSPC, naming ``tmp``) when its folder has less than ``nbytes`` free."""
    import errno

    try:
        st = os.statvfs(Path(tmp).parent)
    except (OSError, AttributeError):
        return
    if st.f_bavail * st.f_frsize < nbytes:
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), os.fspath(tmp))


def _nbytes(*arrays: Any) -> float:
    """The bytes of the arrays a writer stores (float64 and complex128 as written)."""
    return float(sum(np.asarray(a).size * max(8, np.asarray(a).dtype.itemsize) for a in arrays))


def _finish(tmp: Path, path: PathLike) -> None:
    """Validate the temporary file before it replaces the target (a writer bug must not ship)."""
    problems = validate(tmp)
    if problems:
        raise SchemaError(path, f"internal error, written file fails validation: {problems[0]}")


# ---------------------------------------------------------------------------
# validation
# ---------------------------------------------------------------------------
def _meta_problems(obj: h5py.HLObject, where: str, required: bool) -> list[str]:
    if "meta_json" not in obj.attrs:
        return [f"{where}: missing attribute 'meta_json'"] if required else []
    text = _attr_str(obj.attrs["meta_json"])
    if text is None:
        return [f"{where}: attribute 'meta_json' must be a string"]
    try:
        value = json.loads(text)
    except ValueError as exc:
        return [f"{where}: attribute 'meta_json' is not valid JSON ({exc})"]
    if not isinstance(value, dict):
        return [f"{where}: attribute 'meta_json' must hold a JSON object, got {type(value).__name__}"]
    return []


def _names_problems(obj: h5py.HLObject, where: str, attr: str, n: int | None,
                    unique: bool, label: str) -> list[str]:
    if attr not in obj.attrs:
        return [f"{where}: missing attribute '{attr}'"]
    values = _str_list(obj.attrs[attr])
    if values is None:
        return [f"{where}: attribute '{attr}' must be a 1-D array of strings"]
    problems = []
    if n is not None and len(values) != n:
        problems.append(f"{where}: '{attr}' has {len(values)} entries for {n} {label}")
    for i, v in enumerate(values):
        if not v.strip():
            problems.append(f"{where}: '{attr}' entry {i} is empty")
            break
    if unique and len(set(values)) != len(values):
        dup = sorted({v for v in values if values.count(v) > 1})
        problems.append(f"{where}: '{attr}' has duplicates {dup}")
    return problems


def _finite_problem(ds: h5py.Dataset, where: str, axis_label: str = "") -> str | None:
    """First non-finite value of a dataset, read in blocks along the last axis."""
    if ds.size == 0:
        return None
    if ds.ndim == 0:
        if not np.all(np.isfinite(ds[()])):
            return f"{where}: non-finite value"
        return None
    step = max(1, 2_000_000 // max(1, ds.size // ds.shape[-1]))
    for start in range(0, ds.shape[-1], step):
        block = ds[..., start:start + step]
        bad = ~np.isfinite(block)
        if bad.any():
            idx = tuple(int(i) for i in np.argwhere(bad)[0])
            idx = idx[:-1] + (idx[-1] + start,)
            return f"{where}: non-finite value at index {idx}{axis_label}"
    return None


def _signal_group_problems(g: h5py.HLObject, where: str) -> list[str]:
    if not isinstance(g, h5py.Group):
        return [f"{where}: expected a signal group, found a dataset"]
    problems: list[str] = []
    kind = _attr_str(g.attrs.get("kind"))
    if kind != "time_history":
        problems.append(f"{where}: attribute 'kind' must be 'time_history', got {kind!r}")
    n_ch = None
    if "data" not in g or not isinstance(g["data"], h5py.Dataset):
        problems.append(f"{where}: missing dataset 'data'")
    else:
        ds = g["data"]
        n_before = len(problems)
        if ds.dtype != np.float64:
            problems.append(f"{where}/data: dtype must be float64, got {ds.dtype}")
        if ds.ndim != 2:
            problems.append(f"{where}/data: must be 2-D (n_channels, n_samples), got shape {ds.shape}")
        else:
            n_ch, n_s = ds.shape
            if n_ch == 0:
                problems.append(f"{where}/data: no channels (shape {ds.shape})")
            if n_s == 0:
                problems.append(f"{where}/data: zero-length signal (shape {ds.shape})")
            if ds.dtype.kind == "f" and len(problems) == n_before:
                bad = _finite_problem(ds, f"{where}/data", " (channel, sample)")
                if bad:
                    problems.append(bad)
    extra = sorted(set(g.keys()) - {"data"})
    if extra:
        problems.append(f"{where}: unexpected members {extra}")
    fs = _attr_float(g.attrs.get("fs")) if "fs" in g.attrs else None
    if "fs" not in g.attrs:
        problems.append(f"{where}: missing attribute 'fs' (sample rate, Hz)")
    elif fs is None or not math.isfinite(fs) or fs <= 0:
        problems.append(f"{where}: fs={g.attrs['fs']!r} must be a finite number > 0 Hz")
    if "t0" not in g.attrs:
        problems.append(f"{where}: missing attribute 't0' (start time, s)")
    else:
        t0 = _attr_float(g.attrs["t0"])
        if t0 is None or not math.isfinite(t0):
            problems.append(f"{where}: t0={g.attrs['t0']!r} must be a finite number of seconds")
    problems += _names_problems(g, where, "channel_names", n_ch, True, "channels")
    problems += _names_problems(g, where, "units", n_ch, False, "channels")
    problems += _meta_problems(g, where, required=True)
    return problems


def _frf_problems(f: h5py.File) -> list[str]:
    where = "/frf"
    if "frf" not in f:
        return ["/frf: missing FRF group"]
    g = f["frf"]
    if not isinstance(g, h5py.Group):
        return ["/frf: expected a group, found a dataset"]
    problems: list[str] = []
    kind = _attr_str(g.attrs.get("kind"))
    if kind != "frf":
        problems.append(f"{where}: attribute 'kind' must be 'frf', got {kind!r}")
    n_freq = n_out = n_in = None
    if "freq" not in g or not isinstance(g["freq"], h5py.Dataset):
        problems.append(f"{where}: missing dataset 'freq' (Hz)")
    else:
        fr = g["freq"]
        if fr.dtype != np.float64 or fr.ndim != 1 or fr.size == 0:
            problems.append(f"{where}/freq: must be non-empty float64 (n_freq,), got {fr.dtype} {fr.shape}")
        else:
            n_freq = fr.shape[0]
            v = fr[()]
            if not np.all(np.isfinite(v)):
                problems.append(f"{where}/freq: non-finite frequency")
            elif v[0] < 0 or np.any(np.diff(v) <= 0):
                problems.append(f"{where}/freq: must be >= 0 and strictly increasing")
    if "H" not in g or not isinstance(g["H"], h5py.Dataset):
        problems.append(f"{where}: missing dataset 'H'")
    else:
        H = g["H"]
        if H.dtype != np.complex128:
            problems.append(f"{where}/H: dtype must be complex128, got {H.dtype}")
        if H.ndim != 3:
            problems.append(f"{where}/H: must be 3-D (n_out, n_in, n_freq), got shape {H.shape}")
        else:
            n_out, n_in, nf = H.shape
            if n_out == 0 or n_in == 0:
                problems.append(f"{where}/H: empty shape {H.shape}")
            if n_freq is not None and nf != n_freq:
                problems.append(f"{where}/H: {nf} frequency lines but freq has {n_freq}")
            if H.dtype.kind == "c":
                bad = _finite_problem(H, f"{where}/H", " (out, in, freq)")
                if bad:
                    problems.append(bad)
    problems += _names_problems(g, where, "input_names", n_in, True, "inputs")
    problems += _names_problems(g, where, "output_names", n_out, True, "outputs")
    problems += _names_problems(g, where, "input_units", n_in, False, "inputs")
    problems += _names_problems(g, where, "output_units", n_out, False, "outputs")
    problems += _meta_problems(g, where, required=True)
    dims = {"n_out": n_out, "n_in": n_in, "n_freq": n_freq}
    for key in sorted(set(g.keys()) - {"freq", "H"}):
        obj = g[key]
        w = f"{where}/{key}"
        if key not in FRF_EXTRAS:
            problems.append(f"{w}: unknown member (allowed extras: {', '.join(FRF_EXTRAS)})")
            continue
        if not isinstance(obj, h5py.Dataset) or obj.dtype != np.float64:
            problems.append(f"{w}: must be a float64 dataset")
            continue
        want = tuple(dims[d] for d in FRF_EXTRAS[key])
        if None not in want and obj.shape != want:
            problems.append(f"{w}: shape {obj.shape}, expected {want} ({', '.join(FRF_EXTRAS[key])})")
            continue
        bad = _finite_problem(obj, w)
        if bad:
            problems.append(bad)
            continue
        v = obj[()]
        if key.endswith("coherence") and (v.min() < 0 or v.max() > 1 + _COHERENCE_SLACK):
            problems.append(f"{w}: values must lie in [0, 1], found {v.min():.6g} .. {v.max():.6g}")
        if key.endswith("_var") and v.min() < 0:
            problems.append(f"{w}: variances must be >= 0, found {v.min():.6g}")
    return problems


def _hash_part(h: "hashlib._Hash", *parts: Any) -> None:
    """Each part length-prefixed (bytes as they are, anything else as its ``repr``/text)."""
    for p in parts:
        b = p if isinstance(p, (bytes, memoryview)) else str(p).encode("utf-8")
        h.update(len(b).to_bytes(8, "little"))
        h.update(b)


def _hash_dataset(h: "hashlib._Hash", ds: h5py.Dataset) -> None:
    """A dataset's dtype, shape and bytes in C order, read in blocks along the first axis."""
    _hash_part(h, ds.dtype.str, repr(tuple(ds.shape)))
    if ds.ndim == 0 or ds.size == 0:
        _hash_part(h, np.ascontiguousarray(np.asarray(ds[()])).tobytes())
        return
    step = max(1, 4_000_000 // max(1, ds.size // ds.shape[0]))
    for start in range(0, ds.shape[0], step):
        h.update(np.ascontiguousarray(ds[start:start + step]).tobytes())


def run_sha256(f: h5py.File) -> str:
    """SHA-256 of an ``iteration_run`` file's content: its root ``content`` and ``meta_json``
    (the run's settings, history, scalars), every array (name, dtype, shape, bytes) and every
    signal (name, ``fs``, ``t0``, names, units, ``meta_json``, samples), in name order."""
    h = hashlib.sha256()
    _hash_part(h, "rpc-toolkit iteration_run v1", _attr_str(f.attrs.get("content")) or "",
               _attr_str(f.attrs.get("meta_json")) or "")
    for name in sorted(f["arrays"].keys()):
        _hash_part(h, "array", name)
        _hash_dataset(h, f["arrays"][name])
    for name in sorted(f["signals"].keys()):
        g = f["signals"][name]
        _hash_part(h, "signal", name, repr(_attr_float(g.attrs.get("fs"))),
                   repr(_attr_float(g.attrs.get("t0"))),
                   json.dumps(_str_list(g.attrs.get("channel_names", [])) or []),
                   json.dumps(_str_list(g.attrs.get("units", [])) or []),
                   _attr_str(g.attrs.get("meta_json")) or "")
        _hash_dataset(h, g["data"])
    return h.hexdigest()


def _run_sha256_problems(f: h5py.File) -> list[str]:
    """The stored SHA-256 against the content (none stored: a run file of an earlier version,
    accepted; its readers are told, :attr:`RunData.sha256` None)."""
    if RUN_SHA256_ATTR not in f.attrs:
        return []
    stored = _attr_str(f.attrs[RUN_SHA256_ATTR])
    if stored is None or not _SHA256_RE.match(stored):
        return [f"/: attribute '{RUN_SHA256_ATTR}' must be a SHA-256 (64 lowercase hex digits), "
                f"got {f.attrs[RUN_SHA256_ATTR]!r}"]
    if run_sha256(f) != stored:
        return [f"/: the content does not match its SHA-256 ('{RUN_SHA256_ATTR}'): the run file was "
                f"damaged or edited after it was written; it cannot be used (start afresh, or use a "
                f"copy from before)"]
    return []


def _run_problems(f: h5py.File) -> list[str]:
    problems: list[str] = []
    for member in ("arrays", "signals"):
        if member not in f:
            problems.append(f"/{member}: missing group")
        elif not isinstance(f[member], h5py.Group):
            problems.append(f"/{member}: expected a group, found a dataset")
    if problems:
        return problems
    for name, obj in f["arrays"].items():
        w = f"/arrays/{name}"
        if not isinstance(obj, h5py.Dataset):
            problems.append(f"{w}: expected a dataset, found a group")
        elif obj.dtype.kind not in "biufc":
            problems.append(f"{w}: dtype {obj.dtype} is not numeric")
    for name, obj in f["signals"].items():
        problems += _signal_group_problems(obj, f"/signals/{name}")
    if not problems:
        problems += _run_sha256_problems(f)
    return problems


def _root_problems(f: h5py.File) -> tuple[list[str], str | None]:
    problems: list[str] = []
    a = f.attrs
    fmt = _attr_str(a.get("format"))
    if fmt != FORMAT_NAME:
        problems.append(f"/: attribute 'format' must be {FORMAT_NAME!r}, got {fmt!r} "
                        f"(not an rpc-toolkit file?)")
        return problems, None
    if "format_version" not in a:
        problems.append("/: missing attribute 'format_version'")
    else:
        ver = np.asarray(a["format_version"])
        if ver.shape != () or ver.dtype.kind not in "iu":
            problems.append(f"/: format_version must be an integer, got {a['format_version']!r}")
        elif int(ver) > FORMAT_VERSION:
            problems.append(f"/: format_version {int(ver)} is newer than this reader "
                            f"(supports {FORMAT_VERSION}); upgrade rpc-toolkit")
        elif int(ver) < 1:
            problems.append(f"/: format_version {int(ver)} is not a valid version")
    if _attr_str(a.get("creator")) is None:
        problems.append("/: missing string attribute 'creator'")
    created = _attr_str(a.get("created"))
    if created is None:
        problems.append("/: missing string attribute 'created' (ISO 8601 UTC)")
    else:
        try:
            datetime.fromisoformat(created)
        except ValueError:
            problems.append(f"/: created={created!r} is not an ISO 8601 time")
    content = _attr_str(a.get("content"))
    if content not in CONTENT_KINDS:
        problems.append(f"/: content={content!r} must be one of {', '.join(CONTENT_KINDS)}")
        content = None
    problems += _meta_problems(f, "/", required=False)
    return problems, content


def _file_problems(f: h5py.File) -> tuple[list[str], str | None]:
    problems, content = _root_problems(f)
    if content == "time_history":
        if len(f.keys()) == 0:
            problems.append("/: no signal groups")
        for name, obj in f.items():
            problems += _signal_group_problems(obj, f"/{name}")
    elif content == "frf":
        problems += _frf_problems(f)
        extra = sorted(set(f.keys()) - {"frf"})
        if extra:
            problems.append(f"/: unexpected members {extra} in an frf file")
    elif content == "iteration_run":
        problems += _run_problems(f)
        extra = sorted(set(f.keys()) - {"arrays", "signals"})
        if extra:
            problems.append(f"/: unexpected members {extra} in an iteration_run file")
    return problems, content


def _open(path: PathLike) -> h5py.File:
    p = check_input_file(path, SchemaError)
    if p.stat().st_size == 0:
        raise SchemaError(path, "empty file (0 bytes)")
    try:
        return h5py.File(p, "r")
    except OSError as exc:
        raise SchemaError(path, f"not a readable HDF5 file ({exc})") from None


def validate(path: PathLike) -> list[str]:
    """List every way ``path`` breaks HDF5 schema v1 (empty list when valid).

    Checks the root attributes (format, version, creator, creation time,
    content, metadata), then per content kind: each signal group's dataset
    (float64, 2-D, non-empty, finite), ``fs`` > 0, ``t0`` finite, names
    (unique, non-empty) and units (non-empty) matching the channel count; the
    FRF's ``freq``/``H``/extras shapes and values; a run's ``arrays`` and
    ``signals`` groups.

    Parameters
    ----------
    path : str or os.PathLike
        File to check.

    Returns
    -------
    list of str
        One line per problem, each starting with the HDF5 object concerned
        (``"/responses: fs=-1.0 must be ..."``); the file name is not repeated.
        A file that cannot be opened gives a single problem.
    """
    try:
        with _open(path) as f:
            return _file_problems(f)[0]
    except FileFormatError as exc:
        return [exc.problem]
    except FileNotFoundError:
        return ["no such file"]
    except IsADirectoryError:
        return ["is a directory, not a file"]
    except OSError as exc:
        return [f"cannot open ({exc.strerror or exc})"]


def check(path: PathLike) -> Content:
    """Raise :class:`SchemaError` with the first problem if ``path`` is not a valid file.

    Returns
    -------
    str
        The file's ``content`` kind when valid.
    """
    with _open(path) as f:
        problems, content = _file_problems(f)
    if problems:
        raise SchemaError(path, problems[0])
    assert content is not None
    return content  # type: ignore[return-value]


def _open_checked(path: PathLike, allowed: tuple[str, ...]) -> tuple[h5py.File, str]:
    f = _open(path)
    try:
        problems, content = _file_problems(f)
        if problems:
            raise SchemaError(path, problems[0])
        if content not in allowed:
            raise SchemaError(path, f"content is {content!r}, expected "
                              f"{' or '.join(repr(a) for a in allowed)}")
    except BaseException:
        f.close()
        raise
    return f, content  # type: ignore[return-value]


def _read_signal_group(path: PathLike, g: h5py.Group, where: str) -> TimeHistory:
    return make_timehistory(
        path, g["data"][()], float(g.attrs["fs"]), _str_list(g.attrs["channel_names"]) or [],
        _str_list(g.attrs["units"]) or [], float(g.attrs["t0"]),
        json.loads(_attr_str(g.attrs["meta_json"]) or "{}"), where)


def _root_meta(f: h5py.File) -> dict[str, Any]:
    text = _attr_str(f.attrs.get("meta_json"))
    return json.loads(text) if text else {}


# ---------------------------------------------------------------------------
# time histories
# ---------------------------------------------------------------------------
def write_signals(path: PathLike, signals: Mapping[str, TimeHistory], *,
                  meta: Mapping[str, Any] | None = None, force: bool = False) -> Path:
    """Write one or more named time histories to a ``time_history`` file.

    Parameters
    ----------
    path : str or os.PathLike
        Output file (``.h5``).
    signals : mapping of str to TimeHistory
        Group name (e.g. ``"responses"``, ``"wheel_inputs"``) to signal, each
        data shape (n_channels, n_samples), ``fs`` in Hz.  The signal's
        ``meta`` is stored with its group.
    meta : mapping, optional, keyword-only
        File-level metadata (root ``meta_json``), JSON-serialisable.
    force : bool, keyword-only
        Replace an existing file.

    Returns
    -------
    pathlib.Path
        The written file.

    Raises
    ------
    OutputExistsError
        ``path`` exists and ``force`` is False.
    SignalDataError
        A signal is empty, non-finite, or lacks names or units.
    SchemaError
        A group name is not allowed or metadata is not JSON-serialisable.
    """
    if not signals:
        raise SchemaError(path, "nothing to write: no signals given")
    prepared = []
    for name, th in signals.items():
        _check_name(path, name, "signal group")
        if not isinstance(th, TimeHistory):
            raise SchemaError(path, f"signal {name!r} is a {type(th).__name__}, expected TimeHistory")
        check_signal(th, path, f"/{name}")
        prepared.append((name, th, _dump_meta(path, th.meta, f"/{name}")))
    root_meta = _dump_meta(path, meta, "/")
    with atomic_output(path, force=force) as tmp:
        with _writing(tmp, _nbytes(*(th.data for _, th, _ in prepared))) as f:
            _write_root(f, "time_history", root_meta)
            for name, th, mj in prepared:
                _write_signal_group(f, name, th, mj)
        _finish(tmp, path)
    return Path(path)


def read_signals(path: PathLike) -> dict[str, TimeHistory]:
    """Read every time history of a ``time_history`` or ``iteration_run`` file.

    The whole file is validated first.

    Parameters
    ----------
    path : str or os.PathLike
        Input file.

    Returns
    -------
    dict of str to TimeHistory
        Group name to signal (data shape (n_channels, n_samples)), in file order.

    Raises
    ------
    SchemaError
        The file breaks the schema (first problem named) or holds an FRF.
    """
    return read_signal_file(path)[0]


def _signal_parent(f: h5py.File) -> h5py.Group:
    """The group holding an open file's signal groups: ``/signals`` of a run file, else the root."""
    if _attr_str(f.attrs.get("content")) == "iteration_run" and isinstance(f.get("signals"), h5py.Group):
        return f["signals"]
    return f


def _signal_shapes(f: h5py.File) -> dict[str, tuple[int, ...]]:
    """Group name -> shape of its ``data`` dataset, for the signal groups of an open file (root
    groups, or ``/signals``'s), read from the file's metadata without any data."""
    out = {}
    for name, g in _signal_parent(f).items():
        ds = g.get("data") if isinstance(g, h5py.Group) else None
        if isinstance(ds, h5py.Dataset):
            out[name] = tuple(int(k) for k in ds.shape)
    return out


def hdf5_extent(path: PathLike, group: str | None = None) -> tuple[int, int, float] | None:
    """(channels, samples, sample rate in Hz) of the time history :func:`read_timehistory`
    (``group``) would return, from the file's metadata without reading or checking its data;
    None when the file does not say (then the reader refuses it in its own words)."""
    try:
        with _open(path) as f:
            shapes = _signal_shapes(f)
            if group is None:
                group = next(iter(shapes)) if len(shapes) == 1 else "responses"
            shape = shapes.get(group)
            if shape is None or len(shape) != 2:
                return None
            fs = _attr_float(_signal_parent(f)[group].attrs.get("fs"))
    except (OSError, ValueError, KeyError, TypeError):
        return None
    if fs is None or not (fs > 0 and math.isfinite(fs)) or min(shape) < 1:
        return None
    return shape[0], shape[1], fs


def _check_signal_memory(path: PathLike) -> None:
    """Refuse, before the file is validated (which reads every value) or read, signal groups
    that would not fit in memory (:func:`rpc.io._checks.check_read_memory`)."""
    with _open(path) as f:
        shapes = {k: v for k, v in _signal_shapes(f).items() if len(v) == 2}
    if not shapes:
        return
    total = sum(a * b for a, b in shapes.values())
    if len(shapes) == 1:
        (name, (a, b)), = shapes.items()
        check_read_memory(path, total, f"/{name}, {a} channels x {b} samples")
    else:
        check_read_memory(path, total, f"{len(shapes)} signal groups, {total} values")


def read_signal_file(path: PathLike) -> tuple[dict[str, TimeHistory], dict[str, Any]]:
    """As :func:`read_signals`, with the file-level metadata (root ``meta_json``, ``{}`` when
    none): one validated read of a target file gives its signals and its description.  Signal
    groups too large for the memory are refused from their shapes, before any data is read."""
    _check_signal_memory(path)
    f, content = _open_checked(path, ("time_history", "iteration_run"))
    with f:
        parent = _signal_parent(f)
        prefix = "/" if content == "time_history" else "/signals/"
        signals = {name: _read_signal_group(path, g, prefix + name) for name, g in parent.items()}
        return signals, _root_meta(f)


def read_timehistory(path: PathLike, group: str | None = None) -> TimeHistory:
    """Read one time history from an HDF5 file.

    Parameters
    ----------
    path : str or os.PathLike
        ``time_history`` or ``iteration_run`` file.
    group : str, optional
        Signal group name.  If omitted: the only group when there is one,
        else the group called ``responses``; otherwise an error lists the groups.

    Returns
    -------
    TimeHistory
    """
    signals = read_signals(path)
    if group is not None:
        if group not in signals:
            raise SchemaError(path, f"no signal group {group!r}; groups: {', '.join(signals) or 'none'}")
        return signals[group]
    if len(signals) == 1:
        return next(iter(signals.values()))
    if "responses" in signals:
        return signals["responses"]
    raise SchemaError(path, f"{len(signals)} signal groups and none called 'responses'; "
                      f"choose one of: {', '.join(signals)}")


# ---------------------------------------------------------------------------
# FRFs
# ---------------------------------------------------------------------------
def write_frf(path: PathLike, frf: FrequencyResponse | Mapping[str, Any] | None = None, /, *,
              force: bool = False, **fields: Any) -> Path:
    """Write a MIMO FRF to an ``frf`` file.

    Parameters
    ----------
    path : str or os.PathLike
        Output file.
    frf : identification.FrequencyResponse or mapping, optional, positional-only
        The FRF, or a dict of the file's fields (:func:`frf_from_fields`).  Alternatively give
        the fields as keywords (``freq=..., H=..., input_names=..., ...``); not both.
    force : bool, keyword-only
        Replace an existing file.

    The response's ``meta`` is written as the FRF's ``meta_json``, with its ``estimator`` and
    (when set) ``n_realisations`` added unless ``meta`` already has them; the optional arrays
    that are set (``coherence``, ``multiple_coherence``, ``noise_var``, ``distortion_var``)
    are written as datasets.

    Returns
    -------
    pathlib.Path

    Raises
    ------
    OutputExistsError, SchemaError
        Existing file without ``force``; inconsistent shapes, empty names or
        units, non-finite values, coherence outside [0, 1].
    """
    if isinstance(frf, Mapping):
        if fields:
            raise TypeError(f"write_frf: give a dict of fields or keywords, not both (got {sorted(fields)})")
        frf, fields = None, dict(frf)
    if frf is None:
        try:
            frf = frf_from_fields(**fields)
        except (TypeError, ValueError) as exc:
            raise SchemaError(path, f"cannot build FRF: {exc}") from None
    elif fields:
        raise TypeError(f"write_frf: give a FrequencyResponse or fields, not both (got {sorted(fields)})")
    elif not isinstance(frf, FrequencyResponse):
        raise TypeError(f"write_frf: expected a FrequencyResponse, got {type(frf).__name__}")
    meta = dict(frf.meta)
    meta.setdefault("estimator", frf.estimator)
    if frf.n_realisations is not None:
        meta.setdefault("n_realisations", frf.n_realisations)
    meta_json = _dump_meta(path, meta, "/frf")
    extras = frf.extras
    # refuse bad content before touching the disk; the same checks run on the temp file
    for label, arr in (("freq", frf.freq), ("H", frf.H), *extras.items()):
        if not np.all(np.isfinite(arr)):
            raise SchemaError(path, f"{label} holds non-finite values", "/frf")
    for label in ("input_names", "output_names", "input_units", "output_units"):
        if any(not s.strip() for s in getattr(frf, label)):
            raise SchemaError(path, f"{label} has an empty entry", "/frf")
    with atomic_output(path, force=force) as tmp:
        with _writing(tmp, _nbytes(frf.freq, frf.H, *extras.values())) as f:
            _write_root(f, "frf", "{}")
            g = f.create_group("frf")
            g.attrs["kind"] = "frf"
            for label in ("input_names", "output_names", "input_units", "output_units"):
                _write_strings(g, label, getattr(frf, label))
            g.attrs["meta_json"] = meta_json
            g.create_dataset("freq", data=frf.freq.astype(np.float64))
            g.create_dataset("H", data=frf.H.astype(np.complex128))
            for key, arr in extras.items():
                g.create_dataset(key, data=arr.astype(np.float64))
        _finish(tmp, path)
    return Path(path)


def read_frf(path: PathLike) -> FrequencyResponse:
    """Read the FRF of an ``frf`` file (validated first).

    Returns
    -------
    identification.FrequencyResponse
        ``H`` shape (n_out, n_in, n_freq), ``freq`` in Hz, the optional arrays present in the
        file, ``estimator`` and ``n_realisations`` from its metadata, ``meta`` all of it.
    """
    f, _ = _open_checked(path, ("frf",))
    with f:
        g = f["frf"]
        extras = {k: g[k][()] for k in g.keys() if k in FRF_EXTRAS}
        try:
            return frf_from_fields(
                freq=g["freq"][()], H=g["H"][()],
                input_names=tuple(_str_list(g.attrs["input_names"]) or ()),
                output_names=tuple(_str_list(g.attrs["output_names"]) or ()),
                input_units=tuple(_str_list(g.attrs["input_units"]) or ()),
                output_units=tuple(_str_list(g.attrs["output_units"]) or ()),
                extras=extras, meta=json.loads(_attr_str(g.attrs["meta_json"]) or "{}"))
        except ValueError as exc:
            raise SchemaError(path, f"cannot build FRF: {exc}", "/frf") from None


# ---------------------------------------------------------------------------
# iteration runs
# ---------------------------------------------------------------------------
def write_run(path: PathLike, arrays: Mapping[str, Any] | None = None,
              signals: Mapping[str, TimeHistory] | None = None,
              meta: Mapping[str, Any] | None = None, *, force: bool = False,
              carry_from: PathLike | None = None, carry: tuple[str, ...] | list[str] = ()) -> Path:
    """Write an iteration run: numeric arrays, named signals and metadata.

    Parameters
    ----------
    path : str or os.PathLike
        Output file.
    arrays : mapping of str to array_like, optional
        Numeric (bool, int, float, complex) arrays of any shape, e.g.
        ``"rms_error_pct"`` (n_iterations, n_channels).  NaN is allowed here.
    signals : mapping of str to TimeHistory, optional
        E.g. ``"target"``, ``"drive_final"``, ``"response_final"``.
    meta : mapping, optional
        JSON-serialisable run metadata (controller, beta, band, ...).
    force : bool, keyword-only
        Replace an existing file.
    carry_from, carry : keyword-only
        Arrays named ``carry`` copied as they are from ``/arrays`` of the ``iteration_run`` file
        ``carry_from`` (which may be ``path`` itself, replaced only at the end), by HDF5 in
        blocks, without reading them into memory (a run's record of each drive played; a
        name also in ``arrays`` is refused).

    Returns
    -------
    pathlib.Path
    """
    arrays = dict(arrays or {})
    carry = tuple(carry)
    if carry and carry_from is None:
        raise ValueError("carry needs carry_from")
    clash = sorted(set(carry) & set(arrays))
    if clash:
        raise SchemaError(path, f"arrays {clash} given and carried")
    signals = dict(signals or {})
    prepared_arrays = {}
    for name, value in arrays.items():
        _check_name(path, name, "array")
        arr = np.asarray(value)
        if arr.dtype.kind not in "biufc":
            raise SchemaError(path, f"array {name!r} has non-numeric dtype {arr.dtype}", "/arrays")
        prepared_arrays[name] = arr
    prepared_signals = []
    for name, th in signals.items():
        _check_name(path, name, "signal")
        if not isinstance(th, TimeHistory):
            raise SchemaError(path, f"signal {name!r} is a {type(th).__name__}, expected TimeHistory")
        check_signal(th, path, f"/signals/{name}")
        prepared_signals.append((name, th, _dump_meta(path, th.meta, f"/signals/{name}")))
    root_meta = _dump_meta(path, meta, "/")
    nbytes = _nbytes(*prepared_arrays.values(), *(th.data for _, th, _ in prepared_signals))
    with contextlib.ExitStack() as stack:
        src = None
        if carry:
            src = stack.enter_context(_open(carry_from))
            missing = [n for n in carry if not isinstance(src.get(f"arrays/{n}"), h5py.Dataset)]
            if missing:
                raise SchemaError(carry_from, f"no arrays {missing} to carry", "/arrays")
            nbytes += float(sum(src["arrays"][n].nbytes for n in carry))
        _write_run_file(path, force, nbytes, root_meta, prepared_arrays, prepared_signals, src, carry)
    return Path(path)


def _write_run_file(path, force, nbytes, root_meta, prepared_arrays, prepared_signals, src, carry) -> None:
    """:func:`write_run`'s file, its arrays, carried arrays (from the open file ``src``) and signals."""
    with atomic_output(path, force=force) as tmp:
        with _writing(tmp, nbytes) as f:
            _write_root(f, "iteration_run", root_meta)
            ga = f.create_group("arrays", track_order=True)
            for name, arr in prepared_arrays.items():
                ga.create_dataset(name, data=arr)
            for name in carry:
                src.copy(src["arrays"][name], ga, name=name)
            gs = f.create_group("signals", track_order=True)
            for name, th, mj in prepared_signals:
                _write_signal_group(gs, name, th, mj)
            f.flush()
            f.attrs[RUN_SHA256_ATTR] = run_sha256(f)    # of what the file holds, read back
        _finish(tmp, path)


def read_run(path: PathLike, *, skip_arrays: Any = None) -> RunData:
    """Read an ``iteration_run`` file (validated first).

    Parameters
    ----------
    path : str or os.PathLike
    skip_arrays : callable, optional, keyword-only
        ``skip_arrays(name) -> bool``: the arrays not to read (their names in
        :attr:`RunData.skipped`), e.g. a run's record of each drive played when only its state
        is wanted.

    Returns
    -------
    RunData
        ``arrays``, ``signals`` and root ``meta``.
    """
    f, _ = _open_checked(path, ("iteration_run",))
    with f:
        skip = [n for n in f["arrays"] if skip_arrays is not None and skip_arrays(n)]
        arrays = {name: ds[()] for name, ds in f["arrays"].items() if name not in skip}
        arrays = {k: (np.asarray(v) if not isinstance(v, np.ndarray) else v) for k, v in arrays.items()}
        signals = {name: _read_signal_group(path, g, f"/signals/{name}")
                   for name, g in f["signals"].items()}
        return RunData(arrays=arrays, signals=signals, meta=_root_meta(f),
                       sha256=_attr_str(f.attrs.get(RUN_SHA256_ATTR)), skipped=tuple(skip))


def file_info(path: PathLike) -> dict[str, Any]:
    """Summary of a valid file: root attributes, metadata and its objects.

    Returns
    -------
    dict
        ``format_version``, ``creator``, ``created``, ``content``, ``meta``
        and ``objects``: a list of dicts (``path``, ``kind`` and shape
        information: ``n_channels``, ``n_samples``, ``fs`` for signals;
        ``n_out``, ``n_in``, ``n_freq`` for an FRF; ``shape``, ``dtype`` for arrays); for a
        run also ``sha256``, its stored SHA-256 (checked), None when it has none.

    Raises
    ------
    SchemaError
        If the file is not valid.
    """
    check(path)
    with _open(path) as f:
        info: dict[str, Any] = {
            "format_version": int(f.attrs["format_version"]),
            "creator": _attr_str(f.attrs["creator"]),
            "created": _attr_str(f.attrs["created"]),
            "content": _attr_str(f.attrs["content"]),
            "meta": _root_meta(f),
            "objects": [],
        }

        def sig(where: str, g: h5py.Group) -> dict[str, Any]:
            n_ch, n_s = g["data"].shape
            return {"path": where, "kind": "time_history", "n_channels": int(n_ch),
                    "n_samples": int(n_s), "fs": float(g.attrs["fs"]),
                    "channel_names": _str_list(g.attrs["channel_names"])}

        if info["content"] == "time_history":
            info["objects"] = [sig(f"/{n}", g) for n, g in f.items()]
        elif info["content"] == "frf":
            n_out, n_in, n_freq = f["frf"]["H"].shape
            info["objects"] = [{"path": "/frf", "kind": "frf", "n_out": int(n_out), "n_in": int(n_in),
                                "n_freq": int(n_freq),
                                "extras": sorted(k for k in f["frf"].keys() if k in FRF_EXTRAS)}]
        else:
            info["objects"] = (
                [{"path": f"/arrays/{n}", "kind": "array", "shape": list(d.shape), "dtype": str(d.dtype)}
                 for n, d in f["arrays"].items()]
                + [sig(f"/signals/{n}", g) for n, g in f["signals"].items()])
            info["sha256"] = _attr_str(f.attrs.get(RUN_SHA256_ATTR))   # checked; None: none stored
    return info
