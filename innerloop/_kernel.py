"""The compiled closed-loop rig simulation: digital controllers (zero-order hold) around the
plant, Runge-Kutta (Ralston, third order) sub-steps between control samples.  No Python is called inside the loop."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from numba import njit

import plant._physics
from plant._jitcache import invalidate_if_changed

invalidate_if_changed(__file__, plant._physics.__file__, str(Path(__file__).with_name("_laws.py")))

from plant._physics import (ACT0, AUX_CONTACT, N_ACT, N_AUX, STATUS_OK, check_rig_state,
                            record_rig, rig_derivatives, rig_measurements,
                            update_actuator_derivatives)

from ._laws import control_currents  # noqa: E402

__all__ = ["run_rig", "STATUS_ABORT", "abort_exceeded"]

# The run stopped at an abort level (innerloop.abort): after plant._physics's STATUS_* codes.
STATUS_ABORT = 5


@njit(cache=True, error_model="numpy", inline="always")
def abort_exceeded(abort, out, ref, k, info):
    """True when sample ``k`` of ``out`` (time-major rig channels) leaves an abort level.

    ``abort[a]`` = (channel index in ``out``, reference index r, level): the checked value is
    ``out[k, ch]`` (r < 0) or the servo error ``ref[k, r, 0] - out[k, ch]`` (r >= 0, ``ch`` the
    plate position of actuator r); it leaves the level when ``|value| > level``.  On the first
    one, ``info`` = (a, value) and True."""
    for a in range(abort.shape[0]):
        v = out[k, int(abort[a, 0])]
        r = int(abort[a, 1])
        if r >= 0:
            v = ref[k, r, 0] - v
        if abs(v) > abort[a, 2]:
            info[0] = a
            info[1] = v
            return True
    return False


@njit(cache=True, error_model="numpy")
def run_rig(y, ref, kind, gains, cs, bus, act, dt_ctrl, n_sub, defl0, out, info, liftoff,
            model=None, fb_noise=None, fb_step=None, delay_buf=None, abort=None, fb_scale=None,
            fb_rng=None):
    """Simulate ``ref.shape[0]`` control samples from state ``y`` (updated in place).

    Parameters
    ----------
    y : ndarray (N_STATES + bus.nx,)
        Initial state; holds the final state on return.
    ref : ndarray (n, 4, 4)
        Time-major: at each control sample, per actuator, x_d and its first three derivatives
        (SI); for the open-loop kind ``ref[k, j, 0]`` is the valve current (A).
    kind : int
        KIND_NLC, KIND_PID or KIND_OPEN_LOOP.
    gains : ndarray (4, 4)
        Controller gains per actuator (see innerloop._laws).
    cs : ndarray (4, N_CTRL_STATE)
        Controller states, updated in place.
    dt_ctrl : float
        Control sample interval (s); ``n_sub`` RK3 steps of ``dt_ctrl/n_sub`` per sample.
    defl0 : ndarray (4,)
        Static suspension extension subtracted from the recorded deflection (m).
    out : ndarray (n, 39)
        Output channels (plant.channels.RIG_CHANNELS) at each control sample, time-major.
    info : ndarray (3,)
        On failure: (corner code, offending value, sample index).
    liftoff : ndarray (4,)
        Number of samples each tyre was off its plate (updated).
    model : ActuatorPacked, optional
        The actuator parameters the NLC uses for f_p, g_p (model mismatch); default the plant's
        ``act`` (perfect knowledge; see :func:`innerloop._laws.control_currents`).
    fb_noise : ndarray (n, 4, 3), optional
        The realistic rig's feedback transducers: noise added to what controller j reads at
        sample k, ``[x_p, p_b, p_t]`` (m, Pa); the plant's state is not touched.  With it the
        controllers read a copy of the state with the measured values (the NLC then needs
        ``model``: its f_p, g_p are evaluated at the measured x_p, p_b, p_t).
    fb_step : ndarray (3,), optional
        With ``fb_noise``: ADC steps of those readings (m, Pa, Pa); 0 leaves a reading unrounded.
    delay_buf : ndarray (N, 4), optional
        Control delay of N >= 1 samples: the current computed at sample k is applied from
        sample k+N.  Holds the currents in flight (initially the equilibrium currents); updated.
        N = 0: no delay.
    abort : ndarray (n_levels, 3), optional
        Abort levels checked at every control sample on the recorded channels
        (:func:`abort_exceeded`, :meth:`innerloop.abort.AbortLevels.packed`).  When one is left at
        sample k, that sample is completed (its current applied for the sample interval, as a
        controller does) and the run returns :data:`STATUS_ABORT` with ``info`` = (level index,
        value, k + 1 samples recorded); ``y`` and ``cs`` then hold the state to continue from.
    fb_scale : ndarray (3,), optional
        With ``fb_noise``: ``fb_noise`` holds standard normal draws, and the noise on reading q is
        ``fb_noise[k, j, q] * fb_scale[q]`` (the product :func:`plant.imperfections.feedback_noise`
        forms, made here as it is read: one pass over the draws less).
    fb_rng : numpy.random.Generator, optional
        With ``fb_noise`` and ``fb_scale``: the standard normal draws are taken from it as the
        samples are played (12 per sample, actuator after actuator, x_p, p_b, p_t: the order of
        ``fb_rng.standard_normal((n, 4, 3))``, numba's generator giving numpy's numbers), and
        ``fb_noise`` is not read.  Drawn alongside the plant's arithmetic, not in a pass before.

    Without the optional arguments numba compiles the ideal kernel, which runs no extra code.

    Returns
    -------
    int
        Status code (plant._physics.STATUS_*, or :data:`STATUS_ABORT`); 0 when the whole record ran.
    """
    n = ref.shape[0]
    aux = np.zeros((N_AUX, 4))
    k1 = np.empty(y.shape[0])      # N_STATES + the vehicle's element states (bus.nx)
    k2 = np.empty(y.shape[0])
    k3 = np.empty(y.shape[0])
    yt = np.empty(y.shape[0])
    i_cmd = np.empty(4)
    if delay_buf is None:
        i_ctl = i_cmd           # the controller's output is applied at once
    else:
        i_ctl = np.empty(4)     # the controller's output enters the delay line
    ym = np.empty(y.shape[0])
    for j in range(4):
        i_cmd[j] = cs[j, 0] + act.i_off
    h = dt_ctrl / n_sub
    m = y.shape[0]
    aborted = False
    for k in range(n):
        status = check_rig_state(y, act, info, (k & 63) == 0)
        if status != STATUS_OK:
            info[2] = k
            return status
        for sub in range(n_sub):
            # Ralston's third-order Runge-Kutta method, y += h (2 k1 + 3 k2 + 4 k3)/9 with stages at
            # 0, h/2 and 3h/4; its real-axis stability limit h|lambda| < 2.51 covers the stiffest
            # eigenvalue of the rig (the laminar orifice region, docs/model.md).  One call site of
            # the plant's equations: the inlined right-hand side then exists once in the machine
            # code, which keeps the loop in the instruction cache (20 % faster than three copies).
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
                rig_derivatives(src, i_cmd, bus, act, dst, aux)
                if stage == 0:
                    if sub == 0:    # the control sample: measure, control, record
                        rig_measurements(y, bus, act, aux)
                        yc = y          # what the controllers read: the state, or the transducers
                        if fb_noise is not None:
                            for s in range(m):
                                ym[s] = y[s]
                            for j in range(4):
                                for q in range(3):      # x_p, p_b, p_t: states 0, 2, 3 of the actuator
                                    idx = ACT0 + N_ACT * j + (0 if q == 0 else q + 1)
                                    if fb_rng is not None:
                                        v = y[idx] + fb_rng.standard_normal() * fb_scale[q]
                                    elif fb_scale is None:
                                        v = y[idx] + fb_noise[k, j, q]
                                    else:
                                        v = y[idx] + fb_noise[k, j, q] * fb_scale[q]
                                    if fb_step[q] > 0.0:
                                        v = np.rint(v / fb_step[q]) * fb_step[q]   # = np.round
                                    ym[idx] = v
                            yc = ym
                        # one call site of the inlined control laws (instruction cache, as above)
                        control_currents(kind, yc, aux, ref, k, gains, cs, dt_ctrl, act, i_ctl, model)
                        if delay_buf is not None:
                            nd = delay_buf.shape[0]
                            if nd == 0:
                                for j in range(4):
                                    i_cmd[j] = i_ctl[j]
                            else:
                                slot = k % nd
                                for j in range(4):
                                    i_cmd[j] = delay_buf[slot, j]
                                    delay_buf[slot, j] = i_ctl[j]
                        if act.spool == 0.0:
                            for j in range(4):
                                y[ACT0 + N_ACT * j + 4] = i_cmd[j]
                        record_rig(y, i_cmd, aux, k1, defl0, out, k)
                        if abort is not None:
                            aborted = abort_exceeded(abort, out, ref, k, info)
                        for j in range(4):
                            if aux[AUX_CONTACT, j] == 0.0:
                                liftoff[j] += 1.0
                        update_actuator_derivatives(y, i_cmd, aux, act, k1)   # new current
                    for s in range(m):
                        yt[s] = y[s] + 0.5 * h * k1[s]
                elif stage == 1:
                    for s in range(m):
                        yt[s] = y[s] + 0.75 * h * k2[s]
            for s in range(m):
                y[s] += h * (2.0 * k1[s] + 3.0 * k2[s] + 4.0 * k3[s]) / 9.0
        if abort is not None:
            if aborted:
                info[2] = k + 1
                return STATUS_ABORT
    status = check_rig_state(y, act, info, True)
    if status != STATUS_OK:
        info[2] = n
    return status
