"""``rpc validate`` and ``rpc convert``: data-file commands for the ``rpc`` click group.

Both commands are thin: they parse options, call :mod:`rpc.io`, and turn every
failure into one line on stderr and a non-zero exit status (never a
traceback).  Register them in the main group with
``group.add_command(validate_cmd)`` and ``group.add_command(convert_cmd)``.

Exit status: 0 success; 1 invalid or unreadable input, or a conversion that is
refused (e.g. missing units); 2 command-line usage error (click); 3 the output
exists and ``--force`` was not given.
"""

from __future__ import annotations

import json
import os
from typing import Any, Callable, NoReturn

import click

from ..io import errors as _errors
from ..io import formats, hdf5, rpc3
from ..io import read_csv
from plant.signals import SignalError, TimeHistory

__all__ = ["validate_cmd", "convert_cmd", "EXIT_INVALID", "EXIT_EXISTS"]

EXIT_INVALID = 1
"""Exit status for bad input or a refused conversion."""
EXIT_EXISTS = 3
"""Exit status when the output exists and ``--force`` was not given."""


def _fail(message: str, code: int = EXIT_INVALID, as_json: bool = False,
          payload: dict[str, Any] | None = None) -> NoReturn:
    from ._common import json_printed

    line = " ".join(str(message).split())
    if as_json:
        click.echo(json.dumps({**(payload or {}), "ok": False, "error": line, "exit_code": code}))
        json_printed()                # the one JSON document: the rpc group adds none
    click.echo(f"error: {line}", err=True)
    raise SystemExit(code)


def _guard(func: Callable[[], dict[str, Any]], as_json: bool, payload: dict[str, Any]) -> dict[str, Any]:
    """Run ``func`` mapping every failure to one stderr line and an exit status."""
    try:
        return func()
    except _errors.OutputExistsError as exc:
        _fail(str(exc), EXIT_EXISTS, as_json, payload)
    except (_errors.FileFormatError, SignalError, ValueError, TypeError) as exc:
        _fail(str(exc), EXIT_INVALID, as_json, payload)
    except OSError as exc:              # disk full, permissions: the public name, one line
        from ._common import _os_message
        _fail(_os_message(exc), EXIT_INVALID, as_json, payload)
    except MemoryError:
        raise                           # the group's one "out of memory" line
    except Exception as exc:  # a bug must still not print a traceback at the user
        _fail(f"internal error ({type(exc).__name__}: {exc})", EXIT_INVALID, as_json, payload)


def _describe(th: TimeHistory) -> str:
    return f"{th.n_channels} channels x {th.n_samples} samples at {th.fs:g} Hz"


def _th_summary(th: TimeHistory) -> dict[str, Any]:
    return {"n_channels": th.n_channels, "n_samples": th.n_samples, "fs": th.fs, "t0": th.t0,
            "channel_names": list(th.names), "units": list(th.units)}


# ---------------------------------------------------------------------------
# validate
# ---------------------------------------------------------------------------
@click.command("validate")
@click.argument("file", type=click.Path(dir_okay=True, path_type=str))
@click.option("--all", "show_all", is_flag=True, help="List every problem of an HDF5 file, not only the first.")
@click.option("--default-unit", metavar="UNIT", default=None,
              help="RPC III / CSV: accept channels without a unit, giving them UNIT.")
@click.option("--json", "as_json", is_flag=True, help="Print a machine-readable summary on stdout.")
def validate_cmd(file: str, show_all: bool, default_unit: str | None, as_json: bool) -> None:
    """Check FILE (HDF5, RPC III or CSV, chosen by extension) and summarise it.

    Prints "FILE: valid (...)" and exits 0, or prints one error line on
    stderr and exits 1.  A run file's content is checked against its stored
    SHA-256 (one of an earlier version without it is valid, "no SHA-256").
    """
    payload: dict[str, Any] = {"file": file}

    def run() -> dict[str, Any]:
        fmt = formats.format_of(file)
        if fmt == "hdf5":
            if default_unit is not None:
                raise ValueError("--default-unit applies to RPC III and CSV files only")
            problems = hdf5.validate(file)
            if problems:
                if show_all and len(problems) > 1:
                    for p in problems[:-1]:
                        click.echo(f"error: {file}: {p}", err=True)
                more = "" if show_all or len(problems) == 1 else f" (+{len(problems) - 1} more; use --all)"
                payload["problems"] = problems
                raise _errors.SchemaError(file, problems[-1] if show_all else problems[0] + more)
            info = hdf5.file_info(file)
            objs = info["objects"]
            if info["content"] == "frf":
                o = objs[0]
                detail = f"{o['n_out']} outputs x {o['n_in']} inputs x {o['n_freq']} lines"
            else:
                sigs = [o for o in objs if o["kind"] == "time_history"]
                arrays = [o for o in objs if o["kind"] == "array"]
                parts = [f"{o['path'].rsplit('/', 1)[-1]} {o['n_channels']} ch x {o['n_samples']} "
                         f"samples at {o['fs']:g} Hz" for o in sigs]
                detail = f"{len(sigs)} signal group{'s' if len(sigs) != 1 else ''}"
                if parts:
                    detail += ": " + "; ".join(parts)
                if info["content"] == "iteration_run":
                    detail = f"{len(arrays)} arrays, " + detail
                    detail += ("; SHA-256 checked" if info.get("sha256") else
                               "; no SHA-256 (a run file of an earlier version: its content cannot "
                               "be checked)")
            return {"format": "hdf5", "content": info["content"], "detail": detail,
                    "objects": objs, "format_version": info["format_version"]}
        if fmt == "rpc3":
            th = rpc3.read_rpc3(file, default_unit=default_unit)
            detail = (f"{_describe(th)}, {th.meta['rpc3_data_type']}, "
                      f"{th.meta['rpc3_byte_order']} endian")
            return {"format": "rpc3", "content": "time_history", "detail": detail, **_th_summary(th)}
        th = read_csv(file, default_unit=default_unit)
        return {"format": "csv", "content": "time_history", "detail": _describe(th), **_th_summary(th)}

    result = _guard(run, as_json, payload)
    label = {"hdf5": "HDF5", "rpc3": "RPC III", "csv": "CSV"}[result["format"]]
    if as_json:
        click.echo(json.dumps({"file": file, "ok": True, "valid": True, **result}))
    else:
        click.echo(f"{file}: valid ({label} {result['content']}, {result['detail']})")


# ---------------------------------------------------------------------------
# convert
# ---------------------------------------------------------------------------
def _read_input(src: str, group: str | None, default_unit: str | None) -> tuple[TimeHistory, str | None]:
    """The time history to convert and, for HDF5 input, the name of its group."""
    fmt = formats.format_of(src)
    if fmt != "hdf5":
        if group is not None:
            raise ValueError("--group selects a signal group of an HDF5 input; the input is not HDF5")
        return formats.read_timehistory_any(src, default_unit=default_unit), None
    if default_unit is not None:
        raise ValueError("--default-unit applies to RPC III and CSV inputs only")
    signals = hdf5.read_signals(src)
    if group is None:
        if len(signals) == 1:
            group = next(iter(signals))
        elif "responses" in signals:
            group = "responses"
        else:
            hdf5.read_timehistory(src)  # raises the standard "choose one of" error
    return hdf5.read_timehistory(src, group), group


@click.command("convert")
@click.argument("src", metavar="IN", type=click.Path(path_type=str))
@click.argument("dst", metavar="OUT", type=click.Path(path_type=str))
@click.option("--force", is_flag=True, help="Overwrite OUT if it exists.")
@click.option("--int16/--float32", "int16", default=None,
              help="RPC III output: SHORT_INTEGER with per-channel scale (default) or FLOATING_POINT.")
@click.option("--big-endian/--little-endian", "big_endian", default=None,
              help="RPC III output byte order (default little endian, FORMAT=BINARY).")
@click.option("--group", default=None, metavar="NAME",
              help="HDF5 input: signal group to read (default: the only one, else 'responses').")
@click.option("--out-group", default=None, metavar="NAME",
              help="HDF5 output: signal group name (default: the input group's name, else 'signals').")
@click.option("--default-unit", metavar="UNIT", default=None,
              help="RPC III / CSV input: give channels without a unit this UNIT instead of refusing.")
@click.option("--json", "as_json", is_flag=True, help="Print a machine-readable summary on stdout.")
def convert_cmd(src: str, dst: str, force: bool, int16: bool | None, big_endian: bool | None,
                group: str | None, out_group: str | None, default_unit: str | None,
                as_json: bool) -> None:
    """Convert a time history IN to OUT between HDF5 (.h5), RPC III (.rsp .drv .tim .rpc) and CSV.

    The formats follow the extensions.  OUT is written atomically and never
    replaced without --force; on any error it is left untouched.
    """
    payload: dict[str, Any] = {"input": src, "output": dst}

    def run() -> dict[str, Any]:
        out_fmt = formats.format_of(dst)
        formats.format_of(src)
        if out_fmt != "rpc3" and (int16 is not None or big_endian is not None):
            raise ValueError("--int16/--float32 and --big-endian/--little-endian apply to RPC III output only")
        if out_fmt != "hdf5" and out_group is not None:
            raise ValueError("--out-group applies to HDF5 output only")
        from .._guard import refuse_same_file

        refuse_same_file(dst, {"input": src})     # even with --force: the input would be lost
        if os.path.exists(dst) and not force:
            raise _errors.OutputExistsError(dst)  # fail before reading a large input
        th, in_group = _read_input(src, group, default_unit)
        options: dict[str, Any] = {}
        if out_fmt == "rpc3":
            options = {"data_type": "float32" if int16 is False else "int16",
                       "byte_order": "big" if big_endian else "little"}
        elif out_fmt == "hdf5":
            options = {"group": out_group or in_group or "signals"}
        formats.write_timehistory_any(dst, th, force=force, **options)
        return {"format": out_fmt, **{k: v for k, v in options.items()}, **_th_summary(th)}

    result = _guard(run, as_json, payload)
    if as_json:
        click.echo(json.dumps({**payload, "ok": True, **result}))
    else:
        n_ch, n_s, fs = result["n_channels"], result["n_samples"], result["fs"]
        click.echo(f"{src} -> {dst} ({result['format']}, {n_ch} channels x {n_s} samples at {fs:g} Hz)")
