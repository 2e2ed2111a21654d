"""Exception raised by the identification package."""

from __future__ import annotations
from plant.errors import ToolkitError

__all__ = ["IdentificationError"]


class IdentificationError(ToolkitError, ValueError):
    """Bad input to, or an impossible request of, an identification routine.

    Subclasses :class:`ValueError`, so callers that already catch ``ValueError``
    keep working.  The message names the offending argument and shows its value.
    """
