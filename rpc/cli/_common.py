"""What every ``rpc`` command shares: the one-line error exit."""

from __future__ import annotations

import json
import os
import re
import sys
from typing import NoReturn

import click

from plant.errors import one_line
from plant.imperfections import DEFAULT_RIG, RIG_NAMES

__all__ = ["fail", "json_printed", "rig_option", "vehicle_option", "ToolkitGroup", "EXIT_ERROR", "EXIT_EXISTS",
           "EXIT_NOT_CONVERGED", "EXIT_WAITING", "EXIT_INTERRUPTED", "EXIT_ABORTED"]

EXIT_ERROR = 1       # bad input: one line on stderr, nothing written
EXIT_EXISTS = 3      # the output exists and --force was not given
EXIT_NOT_CONVERGED = 4   # rpc iterate: not converged, or stopped at a limit
EXIT_WAITING = 5     # external rig: waiting for a response file (the line names it)
EXIT_ABORTED = 6     # a drive left an abort level while it played: stopped, ramped down to rest
EXIT_INTERRUPTED = 130   # Ctrl-C (128 + SIGINT)
EXIT_BROKEN_PIPE = 141   # the reader of stdout went away (128 + SIGPIPE), as `head` leaves a shell pipeline

_META_ARGS = "rpc.args"
_META_ERROR = "rpc.error"
_META_JSON = "rpc.json_printed"     # the command printed its own JSON document (one per run)

# what to tell a user who pressed Ctrl-C, per command
_RESUME_HINT = {
    "iterate": "the run file holds every finished iteration: add --resume to the same command "
               "to continue",
    "study": "the results table holds every finished point: run the same command again to "
             "continue",
}
_TMP_NAME = re.compile(r"^\.(?P<name>.+)\.[A-Za-z0-9_]{6,}\.(tmp|old)$")




def rig_option(f):
    """``--rig realistic|ideal`` (parameter ``rig_name``), the same on every command that runs the
    simulated rig."""
    return click.option(
        "--rig", "rig_name", default=DEFAULT_RIG, show_default=True, type=click.Choice(RIG_NAMES),
        help="Simulated rig: 'realistic' (data/realistic.toml: valve spool, control delay, noisy "
             "sensors, DAQ chain, oil warm-up, the inner loops tuned for it; docs/realistic.md) or "
             "'ideal' (the model as the paper states it, deterministic).")(f)


def _load_vehicle(ctx: click.Context, param: click.Parameter, value: str | None):
    """``--vehicle``'s value: None when not given (the shipped bus), else the vehicle loaded
    (:func:`plant.vehicles.load_vehicle`; an unknown name or a bad file is one error line naming
    the library, from the ``rpc`` group)."""
    if value is None:
        return None
    from plant.vehicles import load_vehicle

    return load_vehicle(value)


def vehicle_option(f):
    """``--vehicle NAME|FILE`` (parameter ``vehicle``: a :class:`plant.parameters.BusParameters`,
    or None when not given, which is the shipped bus), the same on every command that simulates
    a vehicle (docs/vehicles.md)."""
    return click.option(
        "--vehicle", "vehicle", default=None, metavar="NAME|FILE", callback=_load_vehicle,
        help="The vehicle the simulated rig (or road) carries: a library name (data/vehicles/"
             "NAME.toml, e.g. bus_12m) or a vehicle file (docs/vehicles.md); default the shipped "
             "12 m bus.  Not --specimen (the lab's model of it).")(f)


def json_printed() -> None:
    """Tell the ``rpc`` group that the command printed its own JSON document on stdout (an error
    document, or the status of a call that exits 5): the group then prints no second one."""
    ctx = click.get_current_context(silent=True)
    if ctx is not None:
        ctx.meta[_META_JSON] = True


def fail(message: str, code: int = 1) -> NoReturn:
    """One clear line on stderr (``rpc: error: ...``) and exit ``code``; never a traceback."""
    line = one_line(message)
    ctx = click.get_current_context(silent=True)
    if ctx is not None:
        ctx.meta[_META_ERROR] = line
    click.echo("rpc: error: " + line, err=True)
    sys.exit(code)


def parse_seconds(text: str, option: str, *, zero: bool = True) -> float:
    """``1s``, ``1.5 s`` or ``1`` -> seconds, finite and >= 0 (> 0 when not ``zero``); else one
    line naming ``option`` and exit 1."""
    import math

    t = str(text).strip().lower()
    t = t[:-1].strip() if t.endswith("s") else t
    try:
        v = float(t)
    except ValueError:
        fail(f"{option} {text!r}: expected seconds, e.g. 1s" + (" or 0" if zero else ""))
    if not math.isfinite(v) or v < 0 or (v == 0 and not zero):
        fail(f"{option} {text!r}: must be {'>=' if zero else '>'} 0 s")
    return v


def _option(tokens: list[str], names: tuple[str, ...], default: str) -> str:
    """The value of an option among a command's raw arguments (the last one given)."""
    value = default
    for i, tok in enumerate(tokens):
        if tok in names and i + 1 < len(tokens):
            value = tokens[i + 1]
        for n in names:
            if n.startswith("--") and tok.startswith(n + "="):
                value = tok[len(n) + 1:]
    return value


def _public_name(path: object) -> str:
    """A temporary file's name (``.run.h5.ab12cd.tmp``) shown as the file it stands for."""
    s = os.fspath(path) if isinstance(path, (str, os.PathLike)) else str(path)
    head, tail = os.path.split(s)
    m = _TMP_NAME.match(tail)
    return os.path.join(head, m.group("name")) if m else s


def _os_message(exc: OSError) -> str:
    where = f"{_public_name(exc.filename)}: " if exc.filename else ""
    text = exc.strerror or str(exc)
    if getattr(exc, "errno", None) == 28 or "errno = 28" in text or "No space left" in text:  # ENOSPC
        text = ("no space left on device; what was being written was discarded, no file is left "
                "half-written (free some space and run again)")
    return f"{where}{text}"


class ToolkitGroup(click.Group):
    """The ``rpc`` group: any error a command lets through becomes one line.

    Every error the toolkit raises on purpose derives from :class:`plant.errors.ToolkitError`;
    this is the one place the command line catches it (exit 1, or 3 when an output exists and
    ``--force`` was not given), so that no command can end in a traceback over bad input.  File
    system errors (a missing folder, no permission, a full disk), memory exhaustion, a broken
    worker pool and any unexpected error get the same treatment (``RPC_TRACEBACK=1`` shows the
    traceback of an unexpected one); Ctrl-C prints how to resume and exits 130.  With ``--json``
    the error is also printed on stdout as ``{"error": "...", "exit_code": N}``.
    """

    def resolve_command(self, ctx: click.Context, args):
        cmd_name, cmd, rest = super().resolve_command(ctx, args)
        ctx.meta[_META_ARGS] = (cmd_name, list(rest))
        return cmd_name, cmd, rest

    def _fail(self, ctx: click.Context, message: str, code: int) -> NoReturn:
        import logging
        import warnings

        # no log or warning noise (Dask, h5py) after the one line, while things shut down;
        # restored when the command's context closes (a test runner goes on)
        level = logging.root.manager.disable
        filters = list(warnings.filters)
        logging.disable(logging.CRITICAL)
        warnings.simplefilter("ignore")

        def restore() -> None:
            logging.disable(level)
            warnings.filters[:] = filters
        ctx.call_on_close(restore)
        fail(message, code)

    def _wants_json(self, ctx: click.Context) -> bool:
        _, rest = ctx.meta.get(_META_ARGS, (None, []))
        return "--json" in rest

    def invoke(self, ctx: click.Context):
        try:
            return self._invoke(ctx)
        except SystemExit as exc:
            code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
            if code not in (0, EXIT_NOT_CONVERGED, EXIT_ABORTED) and self._wants_json(ctx) \
                    and not ctx.meta.get(_META_JSON):          # those print their own JSON
                msg = ctx.meta.get(_META_ERROR) or f"exit {code}"
                click.echo(json.dumps({"error": msg, "exit_code": code}))
            raise
        except click.ClickException as exc:       # usage errors: click prints them (exit 2)
            if self._wants_json(ctx):
                click.echo(json.dumps({"error": one_line(exc.format_message()),
                                       "exit_code": exc.exit_code}))
            raise

    def _invoke(self, ctx: click.Context):
        from concurrent.futures.process import BrokenProcessPool

        from plant.errors import ToolkitError

        try:
            return super().invoke(ctx)
        except (SystemExit, click.ClickException, click.exceptions.Exit, click.exceptions.Abort):
            raise
        except KeyboardInterrupt:
            name, rest = ctx.meta.get(_META_ARGS, (None, []))
            hint = _RESUME_HINT.get(name, "no output was replaced; run the same command again")
            if name == "iterate" and not os.path.exists(_option(rest, ("-o", "--output"), "run.h5")):
                hint = "no iteration was finished, nothing was saved; run the same command again"
            self._fail(ctx, f"interrupted; {hint}", EXIT_INTERRUPTED)
        except FileExistsError as exc:        # rpc.io.OutputExistsError among them
            if isinstance(exc, ToolkitError):
                self._fail(ctx, str(exc), EXIT_EXISTS)
            self._fail(ctx, _os_message(exc), EXIT_ERROR)     # e.g. a file where a folder must be
        except ToolkitError as exc:
            self._fail(ctx, str(exc) or type(exc).__name__, EXIT_ERROR)
        except BrokenPipeError:       # `rpc vehicle show X | head`: the reader has gone, say nothing
            try:
                devnull = os.open(os.devnull, os.O_WRONLY)
                os.dup2(devnull, sys.stdout.fileno())
            except (OSError, ValueError):
                pass
            raise SystemExit(EXIT_BROKEN_PIPE)
        except OSError as exc:
            self._fail(ctx, _os_message(exc), EXIT_ERROR)
        except MemoryError:
            self._fail(ctx, "out of memory: the run is too large for this machine (shorten the "
                            "road, target or record)", EXIT_ERROR)
        except BrokenProcessPool as exc:
            self._fail(ctx, f"a worker process died ({one_line(exc) or 'killed'}); the machine may "
                            f"be out of memory: run with --jobs 1 to see the error", EXIT_ERROR)
        except Exception as exc:  # noqa: BLE001 - never a traceback on the command line
            if os.environ.get("RPC_TRACEBACK"):
                raise
            self._fail(ctx, f"internal error: {type(exc).__name__}: {one_line(exc)} (set "
                            f"RPC_TRACEBACK=1 to see where)", EXIT_ERROR)
