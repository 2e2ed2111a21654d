"""What every ``rpc`` command shares: the one-line error exit."""

from __future__ import annotations

import sys
from typing import NoReturn

import click

__all__ = ["fail", "ToolkitGroup", "EXIT_ERROR", "EXIT_EXISTS", "EXIT_NOT_CONVERGED", "EXIT_WAITING"]

EXIT_ERROR = 1       # bad input: one line on stderr, nothing written
EXIT_EXISTS = 3      # the output exists and --force was not given
EXIT_NOT_CONVERGED = 4   # rpc iterate: not converged, or stopped at a limit
EXIT_WAITING = 5     # external rig: waiting for a response file (the line names it)


def fail(message: str, code: int = 1) -> NoReturn:
    """One clear line on stderr (``rpc: error: ...``) and exit ``code``; never a traceback."""
    click.echo("rpc: error: " + " ".join(str(message).split()), err=True)
    sys.exit(code)


class ToolkitGroup(click.Group):
    """The ``rpc`` group: any toolkit error a command lets through becomes one line.

    Every error the toolkit raises on purpose derives from :class:`plant.errors.ToolkitError`;
    this is the one place the command line catches it (exit 1, or 3 when an output exists and
    ``--force`` was not given), so that no command can end in a traceback over bad input.  File
    system errors (a missing folder, no permission) get the same treatment.
    """

    def invoke(self, ctx: click.Context):
        from plant.errors import ToolkitError

        try:
            return super().invoke(ctx)
        except FileExistsError as exc:        # rpc.io.OutputExistsError among them
            fail(str(exc), EXIT_EXISTS)
        except ToolkitError as exc:
            fail(str(exc), EXIT_ERROR)
        except OSError as exc:
            where = f"{exc.filename}: " if exc.filename else ""
            fail(f"{where}{exc.strerror or exc}", EXIT_ERROR)
