"""The road code's error type (a :class:`~plant.errors.ToolkitError`)."""

from __future__ import annotations

from ..errors import ToolkitError

__all__ = ["RoadError"]


class RoadError(ToolkitError, ValueError):
    """A road profile or a road-related argument is invalid."""
