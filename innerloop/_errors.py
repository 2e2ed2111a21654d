"""The inner loop's run errors: the rig left its envelope (:class:`RigLimitError`) or stopped at an
abort level (:class:`RigAbortError`, :mod:`innerloop.abort`).  Both carry the record up to the stop."""

from __future__ import annotations

from typing import Any

from plant.errors import ToolkitError

__all__ = ["RigLimitError", "RigAbortError"]


class RigLimitError(ToolkitError, RuntimeError):
    """A run left the physical envelope of the rig.  ``partial`` holds the samples before it."""

    def __init__(self, message: str, partial: Any = None,
                 kind: str = "", corner: str = "", time: float = float("nan")) -> None:
        super().__init__(message)
        self.partial = partial
        self.kind = kind
        self.corner = corner
        self.time = time


class RigAbortError(RigLimitError):
    """A run stopped at an abort level and was ramped down to rest.

    ``partial`` holds the whole record (up to the abort, then the ramp-down and the hold);
    ``channel`` the channel (or ``servo_error_<corner>``), ``value`` and ``level`` in its SI
    unit, ``time`` (s from the drive's first sample), ``unit``."""

    def __init__(self, message: str, partial: Any = None, *, channel: str = "", value: float = float("nan"),
                 level: float = float("nan"), time: float = float("nan"), unit: str = "",
                 corner: str = "") -> None:
        super().__init__(message, partial, "abort", corner, time)
        self.channel = channel
        self.value = value
        self.level = level
        self.unit = unit

    def record(self) -> dict[str, Any]:
        """The abort as a JSON-ready dict (channel, value, level, unit, time_s, message)."""
        return {"channel": self.channel, "value": float(self.value), "level": float(self.level),
                "unit": self.unit, "time_s": float(self.time), "message": str(self)}
