"""The toolkit's base error type.

Every error the toolkit raises on purpose (a bad parameter file, a malformed signal or file, an
impossible option, a rig that leaves its envelope) derives from :class:`ToolkitError`, so that a
caller (the ``rpc`` command among them) catches one class and prints one line.  Each subclass also
derives from the built-in it resembles (``ValueError`` for bad input, ``RuntimeError`` for a
simulation that cannot go on), so ``except ValueError`` keeps working.

Every toolkit error pickles (``pickle.loads(pickle.dumps(exc))`` gives the same class, message and
attributes), whatever its ``__init__`` signature, so that an error raised in a worker process
(``rpc compare``, ``rpc study``) reaches the parent as itself instead of breaking the pool.
"""

from __future__ import annotations

import pickle

__all__ = ["ToolkitError", "InputError", "one_line"]


def _rebuild(cls: type, args: tuple, state: dict) -> "ToolkitError":
    """Unpickle a toolkit error without calling its ``__init__`` (whose signature may differ)."""
    exc = cls.__new__(cls, *args)
    exc.args = args
    exc.__dict__.update(state)
    return exc


def _picklable(value: object) -> object:
    try:
        pickle.dumps(value)
        return value
    except Exception:  # noqa: BLE001 - anything that cannot cross a process boundary
        if isinstance(value, BaseException):
            return RuntimeError(f"{type(value).__name__}: {value}")
        return repr(value)


def one_line(text: object) -> str:
    """``text`` with every run of whitespace (newlines included) collapsed to one space: how an
    error is shown, on one line."""
    return " ".join(str(text).split())


class ToolkitError(Exception):
    """Base class of every error the rpc toolkit raises on purpose.

    Every toolkit error also derives from the built-in it resembles (``ValueError`` for bad input,
    ``RuntimeError`` for a simulation that cannot go on, ``FileExistsError`` for an output that
    exists); the ``rpc`` command turns any of them into one line and a non-zero exit.

    Examples
    --------
    >>> from plant.errors import ToolkitError
    >>> from plant.units import parse_speed
    >>> try:
    ...     parse_speed("fast")
    ... except ToolkitError as exc:
    ...     print(type(exc).__name__, isinstance(exc, ValueError))
    QuantityError True"""

    def __reduce__(self):
        state = {k: _picklable(v) for k, v in self.__dict__.items()}
        return (_rebuild, (type(self), tuple(_picklable(a) for a in self.args), state))


class InputError(ToolkitError, ValueError):
    """An impossible value given to the toolkit (an option, a length, a speed) where no more
    specific error type applies; the message shows the value."""
