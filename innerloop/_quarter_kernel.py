"""The compiled closed-loop simulation of four quarter buses on their actuators (paper Fig 5).

Same integration as :mod:`innerloop._kernel` (digital controllers with zero-order hold, Ralston
RK3 sub-steps) around :func:`plant._quarter.quarter_derivatives`, with the control laws of
:mod:`innerloop._laws` (``control_currents``, pointed at this layout's actuator states).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from numba import njit

import plant._physics
import plant._quarter
from plant._jitcache import invalidate_if_changed

invalidate_if_changed(__file__, plant._physics.__file__, plant._quarter.__file__,
                      str(Path(__file__).with_name("_laws.py")))

from plant._physics import (AUX_FT, AUX_ZSDD, AUX_ZUDD, N_ACT, N_AUX,  # noqa: E402
                            STATUS_OK, check_rig_state, rig_measurements,
                            update_actuator_derivatives)
from plant._quarter import Q_ACT0, quarter_derivatives  # noqa: E402

from ._laws import control_currents  # noqa: E402

__all__ = ["run_quarter", "N_QUARTER_CHANNELS", "QUARTER_CHANNELS"]

QUARTER_CHANNELS = ("plate_pos", "plate_vel", "chamber_pb", "chamber_pt", "valve_current",
                    "sprung_acc", "unsprung_acc", "tire_force")
N_QUARTER_CHANNELS = len(QUARTER_CHANNELS)


@njit(cache=True, error_model="numpy", inline="always")
def _control_and_record(kind, y, aux, ref, k, gains, cs, dt_ctrl, act, i_cmd, out):
    """Sample the four controllers at step ``k`` (innerloop._laws.control_currents) and record."""
    control_currents(kind, y, aux, ref, k, gains, cs, dt_ctrl, act, i_cmd, None, Q_ACT0)
    for j in range(4):
        b = Q_ACT0 + N_ACT * j
        if act.spool == 0.0:
            y[b + 4] = i_cmd[j]
        out[k, j, 0] = y[b]
        out[k, j, 1] = y[b + 1]
        out[k, j, 2] = y[b + 2]
        out[k, j, 3] = y[b + 3]
        out[k, j, 4] = i_cmd[j]
        out[k, j, 5] = aux[AUX_ZSDD, j]
        out[k, j, 6] = aux[AUX_ZUDD, j]
        out[k, j, 7] = aux[AUX_FT, j]


@njit(cache=True, error_model="numpy")
def run_quarter(y, ref, kind, gains, cs, inv_m, bus, act, dt_ctrl, n_sub, out, info):
    """Simulate ``ref.shape[0]`` control samples of the four quarter buses from ``y`` (in place).

    Arguments as :func:`innerloop._kernel.run_rig` (``ref`` (n, 4, 4), ``gains`` (4, 4), ``cs``
    (4, N_CTRL_STATE)), with ``inv_m`` (4, 2) the reciprocal sprung and unsprung masses and
    ``out`` (n, 4, N_QUARTER_CHANNELS) the recorded channels (:data:`QUARTER_CHANNELS`, SI).
    Returns a plant._physics status code.
    """
    n = ref.shape[0]
    m = y.shape[0]
    aux = np.zeros((N_AUX, 4))
    k1 = np.empty(m)
    k2 = np.empty(m)
    k3 = np.empty(m)
    yt = np.empty(m)
    i_cmd = np.empty(4)
    for j in range(4):
        i_cmd[j] = cs[j, 0] + act.i_off
    h = dt_ctrl / n_sub
    for k in range(n):
        status = check_rig_state(y, act, info, (k & 63) == 0, Q_ACT0)
        if status != STATUS_OK:
            info[2] = k
            return status
        for sub in range(n_sub):
            # Ralston RK3 with one call site of the plant's equations, as in run_rig
            for stage in range(3):
                if stage == 0:
                    src = y
                    dst = k1
                elif stage == 1:
                    src = yt
                    dst = k2
                else:
                    src = yt
                    dst = k3
                quarter_derivatives(src, i_cmd, inv_m, bus, act, dst, aux)
                if stage == 0:
                    if sub == 0:    # the control sample: measure, control, record
                        rig_measurements(y, bus, act, aux)        # reads aux only: the same rates
                        _control_and_record(kind, y, aux, ref, k, gains, cs, dt_ctrl, act, i_cmd, out)
                        update_actuator_derivatives(y, i_cmd, aux, act, k1, Q_ACT0)   # new current
                    for s in range(m):
                        yt[s] = y[s] + 0.5 * h * k1[s]
                elif stage == 1:
                    for s in range(m):
                        yt[s] = y[s] + 0.75 * h * k2[s]
            for s in range(m):
                y[s] += h * (2.0 * k1[s] + 3.0 * k2[s] + 4.0 * k3[s]) / 9.0
    status = check_rig_state(y, act, info, True, Q_ACT0)
    if status != STATUS_OK:
        info[2] = n
    return status
