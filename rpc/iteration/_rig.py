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
    ``meta['max_current_a']`` the per-corner max |valve current| at 5 kHz, ``max_force_n`` the
    per-corner max |A_b p_b - A_t p_t|, and the times of both maxima, ``max_current_time_s``,
    ``max_force_time_s``, from the drive's first sample) and the rig.

    ``controller``: ``"nlc"``/``"pid"`` (the shipped rig, paper gains) or an
    :class:`innerloop.Rig` (used as built).  ``simulate(drive, abort=levels)`` has the rig check
    :class:`innerloop.AbortLevels` at every control sample (:class:`innerloop.RigAbortError`)."""
    from innerloop import Rig, controller_from_name

    from innerloop.rig import actuator_force

    rig = controller if isinstance(controller, Rig) else Rig(controller_from_name(controller))
    cur = [f"valve_{c}_current" for c in CORNERS]

    def simulate(drive: TimeHistory, abort: Any = None) -> TimeHistory:
        res = rig.simulate(drive, abort=abort)
        o = res.outputs
        i_abs = [np.abs(o[n]) for n in cur]
        f_abs = [np.abs(actuator_force(rig.actuator, o[f"chamber_{c}_pb"], o[f"chamber_{c}_pt"]))
                 for c in CORNERS]
        return res.responses(channels, drive.fs, drive.n_samples).with_meta(
            max_current_a=[float(np.max(a)) for a in i_abs],
            max_current_time_s=[float(np.argmax(a)) / o.fs for a in i_abs],
            max_force_n=[float(np.max(a)) for a in f_abs],
            max_force_time_s=[float(np.argmax(a)) / o.fs for a in f_abs])

    return simulate, rig
