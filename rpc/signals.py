"""Re-export of :mod:`plant.signals` (the :class:`TimeHistory` container lives in ``plant``)."""

from plant.signals import SignalError, TimeHistory, resample_history

__all__ = ["TimeHistory", "SignalError", "resample_history"]
