"""The rig's equations, compiled with numba: one place for every equation of the plant.

State vector ``y`` (length :data:`N_STATES` = 38), SI units:

====== ==================================================================================
index  meaning
====== ==================================================================================
0-6    bus positions: z_s, theta, phi, z_uf, phi_uf, z_ur, phi_ur   (m, rad)
7-13   their time derivatives
14+6j  actuator j (FL, FR, RR, RL): x_p, v_p, p_b, p_t, i_v, di_v/dt  (m, m/s, Pa, Pa, A, A/s)
====== ==================================================================================

``i_v`` is the valve-spool position expressed as the equivalent current (Eq 10); it is a state only
when spool dynamics are switched on, otherwise the valve follows the commanded current at once.

The functions here are used by the compiled closed-loop kernel (:mod:`innerloop._kernel`), by the
on-the-road kernel (:func:`run_road` below, wrapped by :mod:`plant.on_road`), by the equilibrium solver and the linearisation, and by
the ``solve_ivp`` reference implementation.  Equations are numbered as in the paper (docs/model.md).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["N_BUS", "N_ACT", "N_STATES", "ACT0", "N_AUX"]

N_BUS = 14          # bus states
N_ACT = 6           # states per actuator
ACT0 = N_BUS        # first actuator state
N_STATES = N_BUS + 4 * N_ACT

# rows of the per-corner auxiliary array ``aux`` (shape (N_AUX, 4)) filled by the RHS
AUX_FT, AUX_CT, AUX_CTD, AUX_DEFL, AUX_DEFLD, AUX_FS, AUX_ZUDD, AUX_ZSDD, AUX_CONTACT, \
    AUX_AP, AUX_FF, AUX_FFD, AUX_FTD, AUX_IV, AUX_CAPB, AUX_CAPT, AUX_SHAPE_SLOPE, AUX_PHIB, AUX_PHIT, AUX_PHISIGN = range(20)
N_AUX = 20


# ---------------------------------------------------------------------------------------------
# Tables and smooth nonlinearities
# ---------------------------------------------------------------------------------------------
@njit(cache=True, error_model="numpy", inline="always")
def interp_extrap(tab, x):
    """Piecewise-linear lookup in a uniform-grid table, extended with the end slopes.

    ``tab`` is a (3, n) array built by :func:`plant.parameters.uniform_table`: row 0 holds
    (x_0, 1/h, n, h) in its first four entries, row 1 the values at x_0 + k*h, row 2 the slope
    of each segment.  O(1) per lookup.
    """
    x0 = tab[0, 0]
    u = (x - x0) * tab[0, 1]
    nseg = int(tab[0, 2]) - 1
    k = int(math.floor(u))
    if k < 0:
        k = 0
    elif k >= nseg:
        k = nseg - 1
    return tab[1, k] + tab[2, k] * (x - (x0 + k * tab[0, 3]))


@njit(cache=True, error_model="numpy", inline="always")
def signed_sqrt(dp, dp_lam):
    """sgn(dp)*sqrt(|dp|) (turbulent orifice, Eq 4-5), regularised for |dp| < dp_lam.

    Below ``dp_lam`` the square root is replaced by the odd cubic
    ``(dp/s)*(5/4 - dp^2/(4*dp_lam^2))`` with ``s = sqrt(dp_lam)``, which matches value and slope at
    ``|dp| = dp_lam`` and has the finite slope ``1.25/s`` at zero (the infinite slope of the square
    root would make the pressure equations infinitely stiff).
    """
    a = abs(dp)
    if a >= dp_lam:
        r = math.sqrt(a)
        return r if dp >= 0.0 else -r
    s = math.sqrt(dp_lam)
    return (dp / s) * (1.25 - 0.25 * (dp * dp) / (dp_lam * dp_lam))


@njit(cache=True, error_model="numpy", inline="always")
def underlapped_flows(pb, pt, inet, act):
    """Flows (q_b into the bottom chamber, q_t out of the top one; m^3/s) of a spool with the
    symmetric underlap ``act.u0`` (A of net current): each metering edge opens by
    ``max(u0 + i, 0)`` (supply -> bottom, top -> return) or ``max(u0 - i, 0)`` (bottom -> return,
    supply -> top), so that near null all four edges pass the valve's null leakage (Merritt,
    Hydraulic Control Systems, sec 5.3, the underlapped four-way valve).  With ``u0 = 0`` these are
    Eq 11-12 of the critically centred valve."""
    a_p = inet + act.u0
    a_m = act.u0 - inet
    if a_p < 0.0:
        a_p = 0.0
    if a_m < 0.0:
        a_m = 0.0
    qb = act.cv * (a_p * signed_sqrt(act.ps - pb, act.dp_lam) - a_m * signed_sqrt(pb - act.pr, act.dp_lam))
    qt = act.cv * (a_p * signed_sqrt(pt - act.pr, act.dp_lam) - a_m * signed_sqrt(act.ps - pt, act.dp_lam))
    return qb, qt


@njit(cache=True, error_model="numpy", inline="always")
def valve_port_functions(pb, pt, current_sign, act):
    """Per-unit-current flows (phi_b, phi_t) of Eq 11-12 for the given sign of the net current.

    Returns ``(phi_b, phi_t)`` with ``q_b = C_v * i * phi_b`` and ``q_t = C_v * i * phi_t``; for
    ``i >= 0`` the bottom chamber is connected to supply and the top one to return, for ``i < 0``
    the other way round.  Units sqrt(Pa).
    """
    if current_sign >= 0.0:
        return (signed_sqrt(act.ps - pb, act.dp_lam), signed_sqrt(pt - act.pr, act.dp_lam))
    return (signed_sqrt(pb - act.pr, act.dp_lam), signed_sqrt(act.ps - pt, act.dp_lam))


@njit(cache=True, error_model="numpy", inline="always")
def coulomb_shape(v, act):
    """Smooth sign of the velocity, s(v) = u / sqrt(1 + u^2) with u = v/v_s (between -1 and 1).

    An algebraic sigmoid rather than tanh: same slope 1/v_s at zero, within 3 % of sgn(v) beyond
    4 v_s, and a square root is several times cheaper than tanh in the hot loop.  Returns
    (s, ds/dv).
    """
    u = v * act.inv_v_coul
    r = 1.0 / math.sqrt(1.0 + u * u)
    return u * r, r * r * r * act.inv_v_coul


@njit(cache=True, error_model="numpy", inline="always")
def friction_force(v, shape, act):
    """Piston friction F_f (N): viscous plus the smooth Coulomb term F_c * s(v) (coulomb_shape)."""
    return act.b_visc * v + act.f_coul * shape


@njit(cache=True, error_model="numpy", inline="always")
def friction_slope(shape_slope, act):
    """dF_f/dv (N*s/m) given ds/dv of :func:`coulomb_shape`."""
    return act.b_visc + act.f_coul * shape_slope


@njit(cache=True, error_model="numpy", inline="always")
def chamber_capacitances(xp, act):
    """beta/V_b(x_p) and beta/V_t(x_p) of Eq 1-2 (Pa/m^3)."""
    return act.beta / (act.Vb + act.Ab * xp), act.beta / (act.Vt - act.At * xp)


# ---------------------------------------------------------------------------------------------
# Bus (Eq 22-27)
# ---------------------------------------------------------------------------------------------
@njit(cache=True, error_model="numpy", inline="always")
def _corner(i, zs_i, zsd_i, zu_i, zud_i, w_i, wd_i, spring, damper, kt, ct, aux):
    """Suspension (Eq 24) and tyre (Eq 23) forces at corner ``i``; fills column i of ``aux``.

    The suspension force is tension-positive (pulls body and axle together): minus the air-spring
    compressive force at compression -(z_si - z_ui) plus the damper force at extension velocity.
    The tyre force is compression-positive and never pulls (lift-off when it would).
    """
    defl = zs_i - zu_i
    defld = zsd_i - zud_i
    fs = -interp_extrap(spring, -defl) + interp_extrap(damper, defld)
    c = w_i - zu_i
    cd = wd_i - zud_i
    ft = 0.0
    contact = 0.0
    if c > 0.0:
        f = kt * c + ct * cd
        if f > 0.0:
            ft = f
            contact = 1.0
    aux[AUX_FT, i] = ft
    aux[AUX_CT, i] = c
    aux[AUX_CTD, i] = cd
    aux[AUX_DEFL, i] = defl
    aux[AUX_DEFLD, i] = defld
    aux[AUX_FS, i] = fs
    aux[AUX_CONTACT, i] = contact
    return fs, ft


@njit(cache=True, error_model="numpy", inline="always")
def bus_derivatives(y, w, wd, w0, wd0, ws, bus, dy, aux):
    """Time derivative of the 7-DOF bus state for given tyre-contact (load-plate or road) motion.

    Parameters
    ----------
    y : ndarray (>= 14,)
        State; ``y[0:7]`` positions, ``y[7:14]`` velocities of the bus.
    w, wd : ndarray (1-D)
        Contact-point heights (m) and velocities (m/s): corner i (FL, FR, RR, RL) is at
        ``w[w0 + i*ws]`` and ``wd[wd0 + i*ws]`` (the rig passes its state vector, the road its
        input arrays: no array views are made in the hot loop, each would cost reference counting).
    bus : BusPacked
    dy : ndarray (>= 14,), out
        ``dy[0:7]`` = velocities, ``dy[7:14]`` = accelerations of
        (z_s, theta, phi, z_uf, phi_uf, z_ur, phi_ur).
    aux : ndarray (N_AUX, 4), out
        Rows AUX_FT .. AUX_ZSDD filled per corner.
    """
    zs, th, ph, zuf, puf, zur, pur = y[0], y[1], y[2], y[3], y[4], y[5], y[6]
    zsd, thd, phd, zufd, pufd, zurd, purd = y[7], y[8], y[9], y[10], y[11], y[12], y[13]
    lf, lr, df, dr, bf, br = bus.lf, bus.lr, bus.d_f, bus.d_r, bus.b_f, bus.b_r
    # Eq 25 (body points z_si) and Eq 26 (wheel centres z_ui), corner by corner
    fs1, ft1 = _corner(0, zs - lf * th + df * ph, zsd - lf * thd + df * phd, zuf + bf * puf,
                       zufd + bf * pufd, w[w0], wd[wd0], bus.spring_f, bus.damper_f, bus.kt_f,
                       bus.ct_f, aux)
    fs2, ft2 = _corner(1, zs - lf * th - df * ph, zsd - lf * thd - df * phd, zuf - bf * puf,
                       zufd - bf * pufd, w[w0 + ws], wd[wd0 + ws], bus.spring_f, bus.damper_f,
                       bus.kt_f, bus.ct_f, aux)
    fs3, ft3 = _corner(2, zs + lr * th - dr * ph, zsd + lr * thd - dr * phd, zur - br * pur,
                       zurd - br * purd, w[w0 + 2 * ws], wd[wd0 + 2 * ws], bus.spring_r,
                       bus.damper_r, bus.kt_r, bus.ct_r, aux)
    fs4, ft4 = _corner(3, zs + lr * th + dr * ph, zsd + lr * thd + dr * phd, zur + br * pur,
                       zurd + br * purd, w[w0 + 3 * ws], wd[wd0 + 3 * ws], bus.spring_r,
                       bus.damper_r, bus.kt_r, bus.ct_r, aux)
    # Eq 27: auxiliary torques
    tarf = bus.kar_f * (puf - ph) + bus.car_f * (pufd - phd)
    tarr = bus.kar_r * (pur - ph) + bus.car_r * (purd - phd)
    tap = bus.kap * th + bus.cap * thd
    # Eq 22 (the inv_* fields are the reciprocal masses and inertias)
    a_zs = -(fs1 + fs2 + fs3 + fs4) * bus.inv_Ms - bus.g
    a_th = (lf * (fs1 + fs2) - lr * (fs3 + fs4) - tap) * bus.inv_Ip
    a_ph = (-df * fs1 - dr * fs4 + df * fs2 + dr * fs3 + tarf + tarr) * bus.inv_Ir
    a_zuf = (ft1 + fs1 + ft2 + fs2) * bus.inv_Muf - bus.g
    a_puf = (bf * (ft1 + fs1) - bf * (ft2 + fs2) - tarf) * bus.inv_Iuf
    a_zur = (ft3 + fs3 + ft4 + fs4) * bus.inv_Mur - bus.g
    a_pur = (br * (ft4 + fs4) - br * (ft3 + fs3) - tarr) * bus.inv_Iur
    for k in range(7):
        dy[k] = y[7 + k]
    dy[7], dy[8], dy[9], dy[10], dy[11], dy[12], dy[13] = a_zs, a_th, a_ph, a_zuf, a_puf, a_zur, a_pur
    # accelerations of the wheel centres and of the body at the suspension points
    aux[AUX_ZUDD, 0] = a_zuf + bf * a_puf
    aux[AUX_ZUDD, 1] = a_zuf - bf * a_puf
    aux[AUX_ZUDD, 2] = a_zur - br * a_pur
    aux[AUX_ZUDD, 3] = a_zur + br * a_pur
    aux[AUX_ZSDD, 0] = a_zs - lf * a_th + df * a_ph
    aux[AUX_ZSDD, 1] = a_zs - lf * a_th - df * a_ph
    aux[AUX_ZSDD, 2] = a_zs + lr * a_th - dr * a_ph
    aux[AUX_ZSDD, 3] = a_zs + lr * a_th + dr * a_ph


@njit(cache=True, error_model="numpy", inline="always")
def tyre_force_rate(i, wdd, bus, aux):
    """dF_t/dt of corner ``i`` (N/s) given the contact-point acceleration ``wdd``.

    Needs ``aux`` filled by :func:`bus_derivatives`.  Zero while the tyre is off the plate.
    """
    if aux[AUX_CONTACT, i] == 0.0:
        return 0.0
    kt = bus.kt_f if i < 2 else bus.kt_r
    ct = bus.ct_f if i < 2 else bus.ct_r
    return kt * aux[AUX_CTD, i] + ct * (wdd - aux[AUX_ZUDD, i])


# ---------------------------------------------------------------------------------------------
# Actuator (Eq 1-9) and the loaded rig
# ---------------------------------------------------------------------------------------------
@njit(cache=True, error_model="numpy", inline="always")
def _actuator(b, y, i_cmd_j, f_tyre, act, dy):
    """Derivatives of one actuator's states starting at ``y[b]`` (Eq 1-13).

    Returns (a_p, F_f, i_v, beta/V_b, beta/V_t, ds/dv of the Coulomb shape, phi_b, phi_t): the
    last five are reused by the NLC at the control sample.
    """
    xp, vp, pb, pt = y[b], y[b + 1], y[b + 2], y[b + 3]
    if act.spool > 0.0:
        iv = y[b + 4]
        dy[b + 4] = y[b + 5]
        dy[b + 5] = act.w_v * act.w_v * (i_cmd_j - iv) - 2.0 * act.z_v * act.w_v * y[b + 5]
    else:
        iv = i_cmd_j
        dy[b + 4] = 0.0
        dy[b + 5] = 0.0
    inet = iv - act.i_off                 # Eq 10
    phib, phit = valve_port_functions(pb, pt, inet, act)
    if act.u0 > 0.0:                      # underlapped spool: all four edges open near null
        qb, qt = underlapped_flows(pb, pt, inet, act)
    else:
        qb = act.cv * inet * phib         # Eq 11: flow into the bottom chamber
        qt = act.cv * inet * phit         # Eq 12: flow out of the top chamber
    qi = act.cl * (pt - pb)               # Eq 3: internal leakage, top -> bottom
    cb, ct = chamber_capacitances(xp, act)
    shape, shape_slope = coulomb_shape(vp, act)
    ff = friction_force(vp, shape, act)
    ap = (act.Ab * pb - act.At * pt - f_tyre - ff) * act.inv_mp - act.g    # Eq 9 (F_L = tyre force)
    dy[b] = vp                                                              # Eq 8
    dy[b + 1] = ap
    dy[b + 2] = cb * (qb - act.Ab * vp + qi)                                # Eq 1
    dy[b + 3] = ct * (-qt + act.At * vp - qi)                               # Eq 2
    return ap, ff, iv, cb, ct, shape_slope, phib, phit


@njit(cache=True, error_model="numpy", inline="always")
def update_actuator_derivatives(y, i_cmd, aux, act, dy, a0=ACT0):
    """Recompute the actuator part of ``dy`` for new currents ``i_cmd``; the bus part, the tyre
    forces in ``aux`` and the mechanical actuator derivatives do not depend on the current.
    ``a0``: index of actuator 0's first state (the rig's layout by default; plant._quarter's)."""
    for j in range(4):
        _actuator(a0 + N_ACT * j, y, i_cmd[j], aux[AUX_FT, j], act, dy)


@njit(cache=True, error_model="numpy", inline="always")
def rig_derivatives(y, i_cmd, bus, act, dy, aux):
    """Time derivative of the full rig state for commanded valve currents ``i_cmd`` (A, (4,)).

    Fills ``dy`` (N_STATES,) and ``aux`` (N_AUX, 4); see the module docstring for the layout.
    The load-plate heights and velocities are the bus's contact-point motion.
    """
    bus_derivatives(y, y, y, ACT0, ACT0 + 1, N_ACT, bus, dy, aux)
    for j in range(4):
        loaded_actuator(j, ACT0 + N_ACT * j, y, i_cmd[j], act, dy, aux)


@njit(cache=True, error_model="numpy", inline="always")
def loaded_actuator(j, b, y, i_cmd_j, act, dy, aux):
    """Derivatives of actuator ``j`` (states from ``y[b]``) under the tyre force ``aux[AUX_FT, j]``;
    stores in column j of ``aux`` what the controllers read at the control sample."""
    ap, ff, iv, cb, ct, th, phib, phit = _actuator(b, y, i_cmd_j, aux[AUX_FT, j], act, dy)
    aux[AUX_AP, j] = ap
    aux[AUX_FF, j] = ff
    aux[AUX_IV, j] = iv
    aux[AUX_CAPB, j] = cb
    aux[AUX_CAPT, j] = ct
    aux[AUX_SHAPE_SLOPE, j] = th
    aux[AUX_PHIB, j] = phib
    aux[AUX_PHIT, j] = phit
    aux[AUX_PHISIGN, j] = 1.0 if iv - act.i_off >= 0.0 else -1.0


@njit(cache=True, error_model="numpy", inline="always")
def rig_measurements(y, bus, act, aux):
    """Rates the NLC needs at a control sample: dF_f/dt and dF_t/dt per actuator (N/s).

    Call right after :func:`rig_derivatives` on the same state (it reads ``aux``); fills rows
    AUX_FFD and AUX_FTD.  Kept out of the Runge-Kutta stages, which do not need them.
    """
    for j in range(4):
        ap = aux[AUX_AP, j]
        aux[AUX_FFD, j] = friction_slope(aux[AUX_SHAPE_SLOPE, j], act) * ap
        aux[AUX_FTD, j] = tyre_force_rate(j, ap, bus, aux)


# ---------------------------------------------------------------------------------------------
# Physical-limit checks
# ---------------------------------------------------------------------------------------------
STATUS_OK, STATUS_NAN, STATUS_END_STOP, STATUS_CAVITATION, STATUS_OVERPRESSURE = 0, 1, 2, 3, 4


@njit(cache=True, error_model="numpy", inline="always")
def check_actuator(j, b, y, act, info):
    """Stroke and chamber-pressure check of actuator ``j`` (states from ``y[b]``); see
    :func:`check_rig_state`."""
    x = y[b]
    if not abs(x) < act.half_stroke:
        if math.isnan(x):
            info[0] = -1.0
            info[1] = b
            return STATUS_NAN
        info[0] = j
        info[1] = x
        return STATUS_END_STOP
    for c in range(2):
        p = y[b + 2 + c]
        if not (act.p_cav <= p <= act.p_max):
            info[0] = j + 10 * c
            info[1] = p
            if math.isnan(p):
                info[0] = -1.0
                info[1] = b + 2 + c
                return STATUS_NAN
            return STATUS_CAVITATION if p < act.p_cav else STATUS_OVERPRESSURE
    return STATUS_OK


@njit(cache=True, error_model="numpy", inline="always")
def check_rig_state(y, act, info, full, a0=ACT0):
    """Return a status code for the rig state; on failure ``info`` = (corner, value).

    Every call checks the stroke and the chamber pressures with comparisons that are false for
    NaN, so a NaN there is caught at once; a NaN elsewhere (bus states) reaches the plates within
    a step through the tyre forces.  With ``full`` all states are tested for NaN/Inf as well
    (the kernel does so every 64 samples and at the end).  ``a0``: index of actuator 0's first
    state (the rig's layout by default; plant._quarter's for the quarter buses).
    """
    for j in range(4):
        status = check_actuator(j, a0 + N_ACT * j, y, act, info)
        if status != STATUS_OK:
            return status
    if full:
        for s in range(y.shape[0]):
            if not math.isfinite(y[s]):
                info[0] = -1.0
                info[1] = s
                return STATUS_NAN
    return STATUS_OK


# ---------------------------------------------------------------------------------------------
# Recording of output channels (layouts named in plant.channels)
# ---------------------------------------------------------------------------------------------
N_BUS_CHANNELS = 19   # tyre force, spindle acc, body acc at corner, suspension deflection (x4), 3 body


@njit(cache=True, error_model="numpy", inline="always")
def record_bus(aux, dy, defl0, out, k, base):
    """Write the bus block of output channels of sample ``k`` into ``out[k]`` from column ``base``.

    Recording is time-major (``out[k, channel]``) so that one sample is one contiguous write; the
    Python wrappers transpose to the toolkit's (n_channels, n_samples) convention.
    """
    for i in range(4):
        out[k, base + i] = aux[AUX_FT, i]
        out[k, base + 4 + i] = aux[AUX_ZUDD, i]
        out[k, base + 8 + i] = aux[AUX_ZSDD, i]
        out[k, base + 12 + i] = aux[AUX_DEFL, i] - defl0[i]
    out[k, base + 16] = dy[7]
    out[k, base + 17] = dy[8]
    out[k, base + 18] = dy[9]


@njit(cache=True, error_model="numpy", inline="always")
def record_rig(y, i_cmd, aux, dy, defl0, out, k):
    """Write the rig's output channels (plant.channels.RIG_CHANNELS) of sample ``k`` into ``out[k]``."""
    for j in range(4):
        b = ACT0 + N_ACT * j
        out[k, j] = y[b]
        out[k, 4 + j] = y[b + 1]
        out[k, 8 + j] = y[b + 2]
        out[k, 12 + j] = y[b + 3]
        out[k, 16 + j] = i_cmd[j]
    record_bus(aux, dy, defl0, out, k, 20)


@njit(cache=True, error_model="numpy", inline="always")
def road_derivatives(y, w, wd, m, bus, dy, aux):
    """Time derivative (14,) of the bus state on the contact motion of sample ``m`` of the
    time-major flat arrays ``w``, ``wd`` (heights and velocities at ``4*m + corner``)."""
    bus_derivatives(y, w, wd, 4 * m, 4 * m, 1, bus, dy, aux)


@njit(cache=True, error_model="numpy", nogil=True)
def run_road(y, w, wd, h, bus, defl0, out, info, liftoff):
    """On-the-road simulation: the bus alone, its tyres on prescribed contact-point motion.

    Parameters
    ----------
    y : ndarray (14,)
        Bus state, updated in place.
    w, wd : ndarray (4 * (2n + 1),)
        Contact heights (m) and velocities (m/s) on the half-step grid t = m*h/2, time-major
        (sample m, corner i at ``4*m + i``), so that each RK4 step k uses samples 2k, 2k+1,
        2k+2 (the bus alone is cheap; classical RK4 at the 0.2 ms step).
    h : float
        Step (s).
    bus : BusPacked
    defl0 : ndarray (4,)
        Static suspension extension subtracted from the recorded deflection (m).
    out : ndarray (n, 23)
        Output channels (plant.channels.ROAD_CHANNELS) at t = k*h, time-major.

    Returns the status code (STATUS_OK or STATUS_NAN with ``info`` = (-1, state index, step)).
    """
    n = out.shape[0]
    aux = np.zeros((N_AUX, 4))
    k1 = np.empty(14)
    k2 = np.empty(14)
    k3 = np.empty(14)
    k4 = np.empty(14)
    yt = np.empty(14)
    dy = np.empty(14)
    for k in range(n):
        for s in range(14):
            if not math.isfinite(y[s]):
                info[0] = -1.0
                info[1] = s
                info[2] = k
                return STATUS_NAN
        m = 2 * k
        road_derivatives(y, w, wd, m, bus, dy, aux)
        for j in range(4):
            out[k, j] = w[4 * m + j]
            if aux[AUX_CONTACT, j] == 0.0:
                liftoff[j] += 1.0
        record_bus(aux, dy, defl0, out, k, 4)
        for s in range(14):
            k1[s] = dy[s]
            yt[s] = y[s] + 0.5 * h * k1[s]
        road_derivatives(yt, w, wd, m + 1, bus, k2, aux)
        for s in range(14):
            yt[s] = y[s] + 0.5 * h * k2[s]
        road_derivatives(yt, w, wd, m + 1, bus, k3, aux)
        for s in range(14):
            yt[s] = y[s] + h * k3[s]
        road_derivatives(yt, w, wd, m + 2, bus, k4, aux)
        for s in range(14):
            y[s] += h / 6.0 * (k1[s] + 2.0 * k2[s] + 2.0 * k3[s] + k4[s])
    return STATUS_OK
