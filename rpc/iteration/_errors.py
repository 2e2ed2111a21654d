"""The iteration's error (:class:`IterationError`), apart so that every module of the
iteration, the settings' own parts included, can raise it."""

from __future__ import annotations

from plant.errors import ToolkitError

__all__ = ["IterationError"]


class IterationError(ToolkitError, ValueError):
    """Bad input to the iteration (target, channels, FRF, options, state file); a
    :class:`~plant.errors.ToolkitError` and a ``ValueError``, its message naming the bad value.

    Examples
    --------
    >>> from rpc.iteration import IterationError, IterationSettings
    >>> try:
    ...     IterationSettings(method="newton")
    ... except IterationError as exc:
    ...     print(exc)
    unknown method 'newton'; choose classic or improved
    """
