"""The rig as a ``simulate(drive) -> responses`` callable."""

from __future__ import annotations

from typing import Any, Callable, Sequence

import numpy as np

from plant.channels import CORNERS
from plant.signals import TimeHistory

__all__ = ["rig_simulator", "Simulate"]

Simulate = Callable[[TimeHistory], TimeHistory]


def rig_simulator(controller: Any, channels: Sequence[str]) -> tuple[Simulate, Any]:
    """A ``simulate(drive) -> responses`` callable for the rig (responses at the drive's rate,
    ``meta['max_current_a']`` the per-corner max |valve current| at 5 kHz) and the rig.

    ``controller``: ``"nlc"``/``"pid"`` (the shipped rig, paper gains) or an
    :class:`innerloop.Rig` (used as built)."""
    from innerloop import Rig, controller_from_name

    rig = controller if isinstance(controller, Rig) else Rig(controller_from_name(controller))
    cur = [f"valve_{c}_current" for c in CORNERS]

    def simulate(drive: TimeHistory) -> TimeHistory:
        res = rig.simulate(drive)
        imax = [float(np.max(np.abs(res.outputs[n]))) for n in cur]
        return res.responses(channels, drive.fs, drive.n_samples).with_meta(max_current_a=imax)

    return simulate, rig
