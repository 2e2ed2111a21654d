"""An independent transcription of the paper's equations against the compiled right-hand side.

The model the kernel integrates (plant/_physics.py) is written for speed: packed parameters,
uniform-grid tables, in-place arrays, the corners unrolled.  Here the same equations are written
again, plainly, from the paper (Eq 1-13 for the actuator, Eq 22-27 for the bus, with the readings
of DESIGN.md section 1 and the sign conventions of docs/conventions.md), taking the parameters
from the unpacked dataclasses (the TOML files' fields) and the suspension tables as given
(piecewise linear, extended with the end slopes).  The two must give the same state derivative on
random states: contact and lift-off, both signs of the valve current, spool dynamics on and off.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from plant import _physics as ph
from plant.parameters import GRAVITY, default_actuator, default_bus, pack_actuator, pack_bus

BUS = default_bus()
ACT = default_actuator()


def _table(x: np.ndarray, y: np.ndarray, q: float) -> float:
    """Piecewise-linear interpolation in (x, y), extended beyond the ends with the end slopes."""
    if q < x[0]:
        return float(y[0] + (y[1] - y[0]) / (x[1] - x[0]) * (q - x[0]))
    if q > x[-1]:
        return float(y[-1] + (y[-1] - y[-2]) / (x[-1] - x[-2]) * (q - x[-1]))
    return float(np.interp(q, x, y))


def _signed_root(dp: float, dp_lam: float) -> float:
    """sgn(dp) sqrt(|dp|), with the documented laminar cubic below dp_lam (docs/model.md)."""
    if abs(dp) >= dp_lam:
        return math.copysign(math.sqrt(abs(dp)), dp)
    s = math.sqrt(dp_lam)
    return dp / s * (1.25 - 0.25 * dp * dp / dp_lam ** 2)


def _suspension(bus, front: bool, zs_i, zsd_i, zu_i, zud_i) -> float:
    """Eq 24, tension-positive: the air spring pushes (compression = z_u - z_s), the damper
    resists extension (table force at extension velocity z_s' - z_u')."""
    sc, sf = (bus.spring_c_front, bus.spring_f_front) if front else (bus.spring_c_rear, bus.spring_f_rear)
    dv, df = (bus.damper_v_front, bus.damper_f_front) if front else (bus.damper_v_rear, bus.damper_f_rear)
    return -_table(sc, sf, zu_i - zs_i) + _table(dv, df, zsd_i - zud_i)


def _tyre(bus, front: bool, xp, xpd, zu, zud) -> float:
    """Eq 23, compression-positive, and a tyre only pushes (lift-off: zero)."""
    kt, ct = (bus.kt_front, bus.ct_front) if front else (bus.kt_rear, bus.ct_rear)
    if xp - zu <= 0.0:
        return 0.0
    return max(kt * (xp - zu) + ct * (xpd - zud), 0.0)


def transcribed_derivative(y: np.ndarray, i_cmd: np.ndarray, bus=BUS, act=ACT) -> np.ndarray:
    """dy/dt of the rig (state layout of docs/model.md) written from the paper's equations."""
    g = GRAVITY
    zs, th, phi, zuf, phuf, zur, phur = y[0:7]
    zsd, thd, phid, zufd, phufd, zurd, phurd = y[7:14]
    lf, lr, d_f, d_r, b_f, b_r = bus.lf, bus.lr, bus.d_front, bus.d_rear, bus.b_front, bus.b_rear
    plate = [y[14 + 6 * j] for j in range(4)]
    plate_v = [y[15 + 6 * j] for j in range(4)]
    # Eq 25: body attachment points; Eq 26: wheel centres (1 FL, 2 FR, 3 RR, 4 RL)
    z_s = [zs - lf * th + d_f * phi, zs - lf * th - d_f * phi, zs + lr * th - d_r * phi, zs + lr * th + d_r * phi]
    v_s = [zsd - lf * thd + d_f * phid, zsd - lf * thd - d_f * phid, zsd + lr * thd - d_r * phid,
           zsd + lr * thd + d_r * phid]
    z_u = [zuf + b_f * phuf, zuf - b_f * phuf, zur - b_r * phur, zur + b_r * phur]
    v_u = [zufd + b_f * phufd, zufd - b_f * phufd, zurd - b_r * phurd, zurd + b_r * phurd]
    front = [True, True, False, False]
    F_s = [_suspension(bus, front[i], z_s[i], v_s[i], z_u[i], v_u[i]) for i in range(4)]
    F_t = [_tyre(bus, front[i], plate[i], plate_v[i], z_u[i], v_u[i]) for i in range(4)]
    # Eq 27
    T_arf = bus.k_roll_front * (phuf - phi) + bus.c_roll_front * (phufd - phid)
    T_arr = bus.k_roll_rear * (phur - phi) + bus.c_roll_rear * (phurd - phid)
    T_ap = bus.k_pitch * th + bus.c_pitch * thd
    # Eq 22
    acc = [
        (-sum(F_s) - bus.sprung_mass * g) / bus.sprung_mass,
        (lf * (F_s[0] + F_s[1]) - lr * (F_s[2] + F_s[3]) - T_ap) / bus.pitch_inertia,
        (-d_f * F_s[0] - d_r * F_s[3] + d_f * F_s[1] + d_r * F_s[2] + T_arf + T_arr) / bus.roll_inertia,
        (F_t[0] + F_s[0] + F_t[1] + F_s[1] - bus.front_mass * g) / bus.front_mass,
        (b_f * (F_t[0] + F_s[0]) - b_f * (F_t[1] + F_s[1]) - T_arf) / bus.front_roll_inertia,
        (F_t[2] + F_s[2] + F_t[3] + F_s[3] - bus.rear_mass * g) / bus.rear_mass,
        (b_r * (F_t[3] + F_s[3]) - b_r * (F_t[2] + F_s[2]) - T_arr) / bus.rear_roll_inertia,
    ]
    dy = np.zeros_like(y)
    dy[0:7] = y[7:14]
    dy[7:14] = acc
    cv = act.rated_flow / (act.rated_current * math.sqrt(act.rated_pressure_drop / 2.0))   # Eq 13
    for j in range(4):
        b = 14 + 6 * j
        xp, vp, pb, pt, iv, ivd = y[b:b + 6]
        if act.spool_dynamics:        # second-order spool: i_v follows the command
            wv = 2 * math.pi * act.spool_natural_frequency
            dy[b + 4] = ivd
            dy[b + 5] = wv * wv * (i_cmd[j] - iv) - 2 * act.spool_damping_ratio * wv * ivd
        else:
            iv = i_cmd[j]
        i_net = iv - act.current_offset                     # Eq 10 (current as spool position)
        lam = act.laminar_pressure_drop
        sg_pos, sg_neg = max(i_net, 0.0), max(-i_net, 0.0)   # Eq 6
        # Eq 11-12 (one C_v for the four metering edges)
        q_b = cv * sg_pos * _signed_root(act.supply_pressure - pb, lam) \
            - cv * sg_neg * _signed_root(pb - act.return_pressure, lam)
        q_t = cv * sg_pos * _signed_root(pt - act.return_pressure, lam) \
            - cv * sg_neg * _signed_root(act.supply_pressure - pt, lam)
        q_i = act.leakage_coefficient * (pt - pb)             # Eq 3
        dy[b + 2] = act.bulk_modulus / (act.volume_bottom + act.area_bottom * xp) \
            * (q_b - act.area_bottom * vp + q_i)              # Eq 1
        dy[b + 3] = act.bulk_modulus / (act.volume_top - act.area_top * xp) \
            * (-q_t + act.area_top * vp - q_i)                # Eq 2
        u = vp / act.coulomb_smoothing_velocity
        F_f = act.viscous_friction * vp + act.coulomb_friction * u / math.sqrt(1 + u * u)
        dy[b] = vp                                            # Eq 8
        dy[b + 1] = (act.area_bottom * pb - act.area_top * pt - F_t[j] - F_f
                     - act.moving_mass * g) / act.moving_mass   # Eq 9, F_L = tyre force
    return dy


def _kernel_derivative(y, i_cmd, act=ACT):
    dy = np.zeros(ph.N_STATES)
    aux = np.zeros((ph.N_AUX, 4))
    ph.rig_derivatives(y, np.asarray(i_cmd, float), pack_bus(BUS), pack_actuator(act), dy, aux)
    return dy


def _random_state(rng: np.random.Generator, act=ACT) -> np.ndarray:
    """A plausible rig state: the bus near its ride height, tyres mostly in contact (a few
    lifted), plates within the stroke, pressures between return and supply."""
    y = np.zeros(ph.N_STATES)
    y[0] = rng.uniform(-0.08, 0.02)                 # body below the undeflected reference
    y[1:3] = rng.uniform(-0.02, 0.02, 2)            # pitch, roll (rad)
    y[3] = rng.uniform(-0.06, 0.01)
    y[4] = rng.uniform(-0.02, 0.02)
    y[5] = rng.uniform(-0.06, 0.01)
    y[6] = rng.uniform(-0.02, 0.02)
    y[7:14] = rng.normal(0, [0.3, 0.2, 0.2, 0.5, 0.5, 0.5, 0.5])
    wheel = [y[3] + BUS.b_front * y[4], y[3] - BUS.b_front * y[4], y[5] - BUS.b_rear * y[6],
             y[5] + BUS.b_rear * y[6]]
    for j in range(4):
        b = 14 + 6 * j
        y[b] = rng.uniform(-0.8, 0.8) * act.half_stroke * 0.5
        if rng.uniform() < 0.3:     # the tyre just touching, plate moving away: it would pull
            y[b] = wheel[j] + rng.uniform(0, 2e-4)
            y[b + 1] = -rng.uniform(0.2, 1.0)
        y[b + 1] = rng.normal(0, 0.3)
        y[b + 2] = rng.uniform(act.return_pressure, act.supply_pressure)
        y[b + 3] = rng.uniform(act.return_pressure, act.supply_pressure)
        y[b + 4] = rng.uniform(-1, 1) * act.rated_current
        y[b + 5] = rng.normal(0, 1.0)
    return y


@pytest.mark.parametrize("spool", [False, True], ids=["static valve", "spool dynamics"])
def test_kernel_rhs_equals_the_transcribed_equations(spool):
    act = ACT.replace(spool_dynamics=spool)
    rng = np.random.default_rng(20261215)
    contact_seen, lifted_seen, pulling_seen, signs = 0, 0, 0, set()
    for _ in range(300):
        y = _random_state(rng, act)
        i_cmd = rng.uniform(-1, 1, 4) * act.rated_current
        mine = transcribed_derivative(y, i_cmd, act=act)
        theirs = _kernel_derivative(y, i_cmd, act=act)
        # scale of each component: accelerations ~ 10 m/s^2, pressure rates ~ 1e9 Pa/s; the
        # tables are reproduced exactly by the kernel's uniform grid, so only rounding remains
        scale = np.maximum(np.abs(mine), 1.0)
        assert np.all(np.abs(mine - theirs) <= 1e-9 * scale), np.argmax(np.abs(mine - theirs) / scale)
        w_u = y[3] + np.array([1, -1]) * BUS.b_front * y[4]
        c, cd = y[14:26:6] - w_u, y[15:27:6] - (y[10] + np.array([1, -1]) * BUS.b_front * y[11])
        lifted_seen += int(np.any(c <= 0))
        contact_seen += int(np.any(c > 0))
        pulling_seen += int(np.any((c > 0) & (BUS.kt_front * c + BUS.ct_front * cd < 0)))
        iv = y[18:38:6] if spool else i_cmd
        signs |= set(np.sign(iv - act.current_offset).tolist())
    # the draw covered what it is meant to cover
    assert contact_seen > 100 and lifted_seen > 20 and pulling_seen > 20 and {-1.0, 1.0} <= signs


def test_transcription_at_rest_is_static_equilibrium():
    """The transcription is a model of its own: at the rig's static equilibrium (solved with the
    kernel) and the holding currents, its accelerations and pressure rates vanish too."""
    from innerloop import PID, Rig

    rig = Rig(PID.paper_road())
    eq = rig.equilibrium()
    dy = transcribed_derivative(eq.y, eq.current)
    assert np.abs(dy[7:14]).max() < 1e-6                  # m/s^2, rad/s^2
    for j in range(4):
        b = 14 + 6 * j
        assert abs(dy[b + 1]) < 1e-6
        # pressure rate x capacitance = net flow into the chamber: below 1e-6 L/s
        cap_b = (ACT.volume_bottom + ACT.area_bottom * eq.y[b]) / ACT.bulk_modulus
        assert abs(dy[b + 2] * cap_b) < 1e-9


def _plate_acceleration(y, i_cmd, bus_p, act_p, j):
    dy = np.zeros(ph.N_STATES)
    aux = np.zeros((ph.N_AUX, 4))
    ph.rig_derivatives(y, i_cmd, bus_p, act_p, dy, aux)
    return dy[ph.ACT0 + ph.N_ACT * j + 1], dy, aux


@pytest.mark.parametrize("branch", [1.0, -1.0], ids=["i > 0", "i < 0"])
def test_nlc_current_gives_the_commanded_jerk_on_the_right_branch(branch):
    """Eq 14-19: with the current the NLC computes for an intermediate control v, the plate's
    jerk x_p''' (differentiated along the model's own flow) is v, when the branch (the sign the
    NLC assumed for the current) is the sign of the current it returns.  On the wrong branch it
    is not: that is why the paper calls it 'near' linearisation."""
    from innerloop._laws import nlc_current, nlc_terms

    bus_p, act_p = pack_bus(BUS), pack_actuator(ACT)
    rng = np.random.default_rng(7)
    from innerloop import PID, Rig

    y0 = Rig(PID.paper_road()).equilibrium().y
    checked = wrong = 0
    for n in range(80):
        y = y0.copy()
        y[7:14] += rng.normal(0, 0.05, 7)
        for j in range(4):
            b = ph.ACT0 + ph.N_ACT * j
            y[b] += rng.normal(0, 2e-3)
            y[b + 1] += rng.normal(0, 0.1)
            y[b + 2:b + 4] += rng.normal(0, 0.3e6, 2)
        j = int(rng.integers(4))
        b = ph.ACT0 + ph.N_ACT * j
        _, dy, aux = _plate_acceleration(y, np.zeros(4), bus_p, act_p, j)
        ph.rig_measurements(y, bus_p, act_p, aux)
        ap = aux[ph.AUX_AP, j]
        # the commanded jerk (m/s^3): one that asks for a current of 0.2-5 mA on the assumed
        # branch, every fourth one a current of the other sign (the assumed branch is then wrong)
        phib, phit = ph.valve_port_functions(y[b + 2], y[b + 3], branch, act_p)
        fp, gp = nlc_terms(y[b + 1], y[b + 2], y[b + 3], aux[ph.AUX_CAPB, j], aux[ph.AUX_CAPT, j],
                           phib, phit, aux[ph.AUX_FTD, j], aux[ph.AUX_FFD, j], act_p)
        v_target = fp + gp * branch * (1 if n % 4 else -1) * rng.uniform(0.2e-3, 5e-3)
        # a reference at the state with x_d''' = v and zero errors: Eq 19 gives v exactly
        i = nlc_current(y[b], y[b + 1], ap, v_target, y[b], y[b + 1], ap, y[b + 2], y[b + 3],
                        aux[ph.AUX_CAPB, j], aux[ph.AUX_CAPT, j], aux[ph.AUX_FTD, j],
                        aux[ph.AUX_FFD, j], 1e6, 1e4, 1e2, branch * 1e-3, aux[ph.AUX_PHIB, j],
                        aux[ph.AUX_PHIT, j], aux[ph.AUX_PHISIGN, j], act_p)
        if abs(i) >= 0.999 * ACT.rated_current:
            continue                               # saturated: no linearisation to check
        i_cmd = np.zeros(4)
        i_cmd[j] = i
        _, f, _ = _plate_acceleration(y, i_cmd, bus_p, act_p, j)
        h = 1e-7                                   # s, central difference along the flow
        a_plus, _, _ = _plate_acceleration(y + h * f, i_cmd, bus_p, act_p, j)
        a_minus, _, _ = _plate_acceleration(y - h * f, i_cmd, bus_p, act_p, j)
        jerk = (a_plus - a_minus) / (2 * h)
        right = np.sign(i - ACT.current_offset) == branch
        if right:
            assert jerk == pytest.approx(v_target, abs=0.02 + 1e-4 * abs(v_target))
            checked += 1
        elif abs(jerk - v_target) > 1.0:
            wrong += 1
    assert checked >= 20
    assert wrong >= 3      # the check can tell: off the branch the jerk misses v

