"""Control laws of the inner loops, compiled with numba so the closed-loop kernel calls them
without leaving machine code.  The plant's equations are imported from :mod:`plant._physics`
(the NLC's "perfect knowledge" model is the plant's own model), never copied.

Per actuator the kernel passes the sampled measurements and a small controller-state array
``cs`` (length :data:`N_CTRL_STATE`):

=====  ==========================================================================
cs[0]  previous net current (A): its sign picks the branch of g_p (paper, Eq 16-17)
cs[1]  integral of the position error (m*s), PID only
cs[2]  tared differential pressure Delta-p_0 (Pa), PID only (set at equilibrium)
=====  ==========================================================================

Gains (row ``gains[j]``): NLC ``[k1, k2, k3, -]`` (1/s^3, 1/s^2, 1/s); PID
``[K_P (A/m), K_I (A/(m*s)), K_D (A*s/m), K_dp (A/Pa)]``.
"""

from __future__ import annotations

from numba import njit

import plant._physics
from plant._jitcache import invalidate_if_changed

invalidate_if_changed(__file__, plant._physics.__file__)

from plant._physics import (ACT0, AUX_AP, AUX_CAPB, AUX_CAPT, AUX_FFD, AUX_FTD, AUX_PHIB, AUX_PHISIGN,
                            AUX_PHIT, N_ACT, chamber_capacitances,
                            valve_port_functions)

__all__ = ["KIND_NLC", "KIND_PID", "KIND_OPEN_LOOP", "N_CTRL_STATE"]

KIND_NLC, KIND_PID, KIND_OPEN_LOOP = 0, 1, 2
N_CTRL_STATE = 3


@njit(cache=True, error_model="numpy", inline="always")
def nlc_terms(vp, pb, pt, cb, ct, phib, phit, dfl, dff, act):
    """f_p (m/s^3) and g_p (m/(s^3*A)) of Eq 15-16: x_p''' = f_p + g_p * i_net (Eq 14).

    ``cb``, ``ct`` are the chamber capacitances beta/V_b(x_p), beta/V_t(x_p) (Pa/m^3); ``phib``,
    ``phit`` the valve port functions of Eq 16 for the sign of the current (valve_port_functions);
    ``dfl`` and ``dff`` are the tyre-force and friction-force rates (N/s); under the paper's
    perfect-knowledge assumption they come from the model states.
    """
    leak = act.cl * (pt - pb)
    fp = (-vp * (act.Ab * act.Ab * cb + act.At * act.At * ct)
          + act.Ab * cb * leak + act.At * ct * leak - dfl - dff) * act.inv_mp
    gp = act.cv * (act.Ab * cb * phib + act.At * ct * phit) * act.inv_mp
    return fp, gp


@njit(cache=True, error_model="numpy", inline="always")
def _saturate(i, act):
    if i > act.i_max:
        return act.i_max
    if i < -act.i_max:
        return -act.i_max
    return i


@njit(cache=True, error_model="numpy", inline="always")
def nlc_current(xd, xd1, xd2, xd3, xp, vp, ap, pb, pt, cb, ct, dfl, dff, k1, k2, k3, prev,
                phib, phit, phi_sign, act):
    """Near input-output linearising control (Eq 17, 19), saturated at the rated current.

    ``xd .. xd3``: reference and its first three derivatives (m, m/s, m/s^2, m/s^3); ``prev``:
    the previous net current (A), whose sign picks the branch of g_p (paper).  ``phib``, ``phit``
    are the port functions the plant evaluated for the sign ``phi_sign`` of its valve current;
    they are reused when that sign is the controller's, recomputed otherwise (spool dynamics on).
    Returns the current (A).
    """
    v = xd3 - k3 * (ap - xd2) - k2 * (vp - xd1) - k1 * (xp - xd)        # Eq 19
    sign = 1.0 if prev >= 0.0 else -1.0
    if sign != phi_sign:
        phib, phit = valve_port_functions(pb, pt, sign, act)
    fp, gp = nlc_terms(vp, pb, pt, cb, ct, phib, phit, dfl, dff, act)
    if gp > 1e-12:
        inet = (v - fp) / gp                                                # Eq 17
    else:   # the chosen valve edge has no pressure drop left: push in the requested direction
        inet = act.i_max if v - fp >= 0.0 else -act.i_max
    return _saturate(inet + act.i_off, act)


@njit(cache=True, error_model="numpy", inline="always")
def pid_current(xd, xd1, xp, vp, pb, pt, kp, ki, kd, kdp, integral, dp0, act):
    """PID + Delta-p control (Eq 21 as corrected in DESIGN.md), saturated at the rated current.

    ``i = K_P e + K_I int(e) + K_D e' - K_dp (Delta-p - Delta-p_0)`` with ``e = x_d - x_p`` and
    ``e' = x_d' - v_p`` (measured velocity); ``Delta-p_0`` is the differential pressure tared at
    the static equilibrium, so the Delta-p loop damps without fighting the static wheel load.
    Returns (current (A), saturated?).
    """
    e = xd - xp
    i = kp * e + ki * integral + kd * (xd1 - vp) - kdp * ((pb - pt) - dp0)
    isat = _saturate(i, act)
    return isat, isat != i


@njit(cache=True, error_model="numpy", inline="always")
def control_currents(kind, y, aux, ref, k, gains, cs, dt, act, i_out, model=None, a0=ACT0):
    """Sample all four controllers at control step ``k``; writes the currents ``i_out`` (A, (4,)).

    ``aux`` must hold the auxiliary quantities of the current state (filled by
    ``rig_derivatives`` and ``rig_measurements``).  ``ref`` (n, 4, 4), time-major: sample,
    actuator, derivative order.  For ``KIND_OPEN_LOOP`` ``ref[k, j, 0]`` is the valve current (A).
    The integrator of the PID stops while the output is saturated (anti-windup).

    ``model`` (optional, an ``ActuatorPacked``): the actuator parameters the NLC *believes*
    (model mismatch).  Without it (the default) the NLC uses the plant's own ``act`` and the
    capacitances and port functions the plant evaluated (perfect knowledge); numba prunes the
    branch, so the default costs nothing.  With it, f_p and g_p of Eq 15-16 are evaluated from
    ``model`` (chamber capacitances at the measured x_p, port functions at the measured
    pressures); the measured rates dF_t/dt and dF_f/dt still come from the plant states.

    ``a0``: index of actuator 0's first state in ``y`` (the rig's layout by default; the quarter
    buses of plant._quarter pass theirs).
    """
    for j in range(4):
        b = a0 + N_ACT * j
        if kind == KIND_NLC and model is not None:
            cbm, ctm = chamber_capacitances(y[b], model)
            # phi_sign 0.0 matches neither branch: nlc_current evaluates the model's port functions
            i = nlc_current(ref[k, j, 0], ref[k, j, 1], ref[k, j, 2], ref[k, j, 3], y[b], y[b + 1],
                            aux[AUX_AP, j], y[b + 2], y[b + 3], cbm, ctm,
                            aux[AUX_FTD, j], aux[AUX_FFD, j], gains[j, 0], gains[j, 1], gains[j, 2],
                            cs[j, 0], 0.0, 0.0, 0.0, model)
        elif kind == KIND_NLC:
            i = nlc_current(ref[k, j, 0], ref[k, j, 1], ref[k, j, 2], ref[k, j, 3], y[b], y[b + 1],
                            aux[AUX_AP, j], y[b + 2], y[b + 3], aux[AUX_CAPB, j], aux[AUX_CAPT, j],
                            aux[AUX_FTD, j], aux[AUX_FFD, j], gains[j, 0], gains[j, 1], gains[j, 2],
                            cs[j, 0], aux[AUX_PHIB, j], aux[AUX_PHIT, j], aux[AUX_PHISIGN, j], act)
        elif kind == KIND_PID:
            i, saturated = pid_current(ref[k, j, 0], ref[k, j, 1], y[b], y[b + 1], y[b + 2], y[b + 3],
                                       gains[j, 0], gains[j, 1], gains[j, 2], gains[j, 3], cs[j, 1],
                                       cs[j, 2], act)
            if not saturated:
                cs[j, 1] += (ref[k, j, 0] - y[b]) * dt
        else:
            i = _saturate(ref[k, j, 0], act)
        i_out[j] = i
        cs[j, 0] = i - act.i_off
