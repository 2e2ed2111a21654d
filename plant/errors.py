"""The toolkit's base error type.

Every error the toolkit raises on purpose (a bad parameter file, a malformed signal or file, an
impossible option, a rig that leaves its envelope) derives from :class:`ToolkitError`, so that a
caller (the ``rpc`` command among them) catches one class and prints one line.  Each subclass also
derives from the built-in it resembles (``ValueError`` for bad input, ``RuntimeError`` for a
simulation that cannot go on), so ``except ValueError`` keeps working.
"""

from __future__ import annotations

__all__ = ["ToolkitError", "InputError"]


class ToolkitError(Exception):
    """Base class of every error the rpc toolkit raises on purpose."""


class InputError(ToolkitError, ValueError):
    """An impossible value given to the toolkit (an option, a length, a speed) where no more
    specific error type applies; the message shows the value."""
