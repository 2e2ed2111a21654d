"""Pole placement of the NLC from a stability analysis of the sampled closed loop (issue 12).

The paper places the NLC's error poles (Eq 20) as if the linearisation were exact.  On the
realistic rig it is not: the servovalve spool (2nd order, ~100 Hz) and the control delay sit
between the law and the flow, and the NLC's model holds nameplate values.  The paper's poles
(-1000/-900 rad/s, 159/143 Hz) lie above the valve's bandwidth and the loop is unstable.

This module linearises **one control sample** of the compiled closed loop (the same kernel the
simulator runs: plant, spool, delay line, the NLC with its model) about the static equilibrium,
by central differences, and reads the loop's modes from the eigenvalues of that map:
``s = fs * log(lambda)``.  :func:`design_nlc_poles` scales the paper's poles down until every
loop mode above ``min_frequency`` keeps ``min_damping`` in every case of an uncertainty set
(spool bandwidth and damping, one more sample of delay, the model's errors reversed or absent,
the oil cold and warm).  The linearisation at rest does not see the large-signal effects (valve
edges switching, the load pressure moving the port gains), so the margin is a design rule, and
the chosen poles are checked on roads by simulation (tests/test_nlc_design.py, docs/realistic.md).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

import plant._physics as ph
from plant.channels import RIG_CHANNELS
from plant.imperfections import RigImperfections, default_imperfections
from plant.parameters import ActuatorParameters, ParameterError, default_actuator, default_rig_settings

from ._kernel import run_rig
from .controllers import NLC

__all__ = ["LoopModes", "loop_modes", "design_cases", "design_nlc_poles", "NlcDesign"]


@dataclass(frozen=True)
class LoopModes:
    """Closed-loop modes of a rig at rest: natural frequency (Hz) and damping ratio, per mode."""

    freq_hz: np.ndarray
    damping: np.ndarray

    def least_damped(self, min_frequency: float) -> tuple[float, float]:
        """(damping ratio, frequency Hz) of the least damped mode above ``min_frequency`` Hz."""
        sel = self.freq_hz > min_frequency
        if not np.any(sel):
            return 1.0, float("nan")
        k = int(np.argmin(np.where(sel, self.damping, np.inf)))
        return float(self.damping[k]), float(self.freq_hz[k])


def _one_sample_jacobian(rig) -> np.ndarray:
    """Jacobian of the map (plant state, delay line) -> the same one control sample later, at the
    rig's static equilibrium with the reference held there (square, N_STATES + 4 N_delay)."""
    imp = rig.imperfections
    n_delay = imp.delay_samples if imp is not None and imp.delay else 0
    eq = rig.equilibrium()
    y0 = eq.y.copy()
    cs0 = rig._initial_controller_state(eq)
    i0 = cs0[:, 0] + rig._act.i_off
    ref = np.zeros((1, 4, 4))
    for j in range(4):
        ref[0, j, 0] = y0[ph.ACT0 + ph.N_ACT * j]
    gains = np.ascontiguousarray(rig.controller.gains())
    model = rig._model if rig._model is not None else rig._nominal
    defl = np.ascontiguousarray(eq.deflection)
    m = y0.size
    z0 = np.concatenate([y0, np.tile(i0, n_delay)])

    def step(z: np.ndarray) -> np.ndarray:
        y = z[:m].copy()
        buf = z[m:].reshape(n_delay, 4).copy()
        out = np.empty((1, len(RIG_CHANNELS)))
        run_rig(y, ref, rig.controller.kind, gains, cs0.copy(), rig._bus, rig._act, 1.0 / rig.fs,
                rig.substeps, defl, out, np.zeros(3), np.zeros(4), model, np.zeros((1, 4, 3)),
                np.zeros(3), buf)
        # the kernel used slot 0 (sample k = 0): the next sample reads the next-oldest entry
        return np.concatenate([y, np.roll(buf, -1, axis=0).ravel()])

    scale = np.maximum(np.abs(z0), 1e-3)
    for j in range(4):
        b = ph.ACT0 + ph.N_ACT * j
        scale[b + 2] = scale[b + 3] = 1e6                 # pressures: 1 MPa scale
    scale[m:] = max(rig._act.i_max, 1e-3)
    jac = np.empty((z0.size, z0.size))
    for k in range(z0.size):
        d = 1e-6 * scale[k]
        zp, zm = z0.copy(), z0.copy()
        zp[k] += d
        zm[k] -= d
        jac[:, k] = (step(zp) - step(zm)) / (2.0 * d)
    return jac


def loop_modes(rig) -> LoopModes:
    """Modes of ``rig`` (an :class:`innerloop.Rig`, realistic or not) linearised at rest over one
    control sample; each complex pair appears twice."""
    lam = np.linalg.eigvals(_one_sample_jacobian(rig)).astype(complex)
    lam = lam[np.abs(lam) > 1e-12]                      # pure delays: no continuous mode
    s = np.log(lam) * rig.fs
    wn = np.abs(s)
    return LoopModes(wn / (2.0 * np.pi), -s.real / np.maximum(wn, 1e-12))


def design_cases(imp: RigImperfections) -> dict[str, RigImperfections]:
    """The uncertainty set of the design: the realistic rig as shipped, and each parameter moved
    to one end of its range (one at a time): spool bandwidth -/+ ``nlc_spool_spread``, spool
    damping at ``nlc_spool_damping_low``, ``nlc_extra_delay`` more samples, the NLC model's
    errors reversed and absent, the oil at its initial and final temperatures."""
    wv = imp.spool_natural_frequency
    cases = {"nominal": imp,
             "spool slow": imp.replace(spool_natural_frequency=wv * (1 - imp.nlc_spool_spread)),
             "spool fast": imp.replace(spool_natural_frequency=wv * (1 + imp.nlc_spool_spread)),
             "spool damping low": imp.replace(spool_damping_ratio=imp.nlc_spool_damping_low),
             "delay +": imp.replace(delay=True, delay_samples=imp.delay_samples + imp.nlc_extra_delay)}
    if imp.nlc_model:
        cases["model errors reversed"] = imp.replace(
            nlc_model_errors=tuple((k, -e) for k, e in imp.nlc_model_errors))
        cases["model exact"] = imp.replace(nlc_model=False)
    return cases


@dataclass(frozen=True)
class NlcDesign:
    """Result of :func:`design_nlc_poles`: the poles (rad/s, FL FR RR RL), the scale of the
    paper's poles, and per case the least-damped loop mode (damping, Hz) at those poles."""

    poles: tuple[float, float, float, float]
    scale: float
    cases: dict[str, tuple[float, float]]
    min_damping: float


def _case_temperatures(imp: RigImperfections) -> list[float | None]:
    return [imp.initial_temperature, imp.final_temperature] if imp.oil else [None]


def design_nlc_poles(imp: RigImperfections | None = None, actuator: ActuatorParameters | None = None,
                     base_poles=None) -> NlcDesign:
    """Largest scale ``s`` (a multiple of ``imp.nlc_scale_step``, at most 1) of ``base_poles``
    (default the paper's road poles, data/rig.toml) whose loop keeps every mode above
    ``imp.nlc_min_frequency`` damped by ``imp.nlc_min_damping`` in every :func:`design_cases`
    case at both oil temperatures.  Raises :class:`ParameterError` when no scale down to one
    step passes."""
    from .rig import Rig

    imp = imp or default_imperfections()
    act = actuator or default_actuator()
    base = np.asarray(base_poles if base_poles is not None else default_rig_settings().nlc_poles, float)
    step = imp.nlc_scale_step
    n_steps = int(round(1.0 / step))
    rigs = []
    for name, case in design_cases(imp).items():
        for temp in _case_temperatures(case):
            rigs.append((f"{name}" + ("" if temp is None else f", oil {temp:g} degC"), case, temp))
    for k in range(n_steps, 0, -1):
        scale = round(k * step, 10)
        poles = tuple(float(p) for p in scale * base)
        worst: dict[str, tuple[float, float]] = {}
        ok = True
        for label, case, temp in rigs:
            rig = Rig(NLC(poles), actuator=act, imperfections=case,
                      nlc_model=case.nlc_model_actuator(act))
            if temp is not None:
                rig._set_temperature(temp)
            z, f = loop_modes(rig).least_damped(case.nlc_min_frequency)
            worst[label] = (z, f)
            if z < imp.nlc_min_damping:
                ok = False
                break
        if ok:
            return NlcDesign(poles, scale, worst, imp.nlc_min_damping)
    raise ParameterError(f"no NLC pole scale down to {step:g} x {base.tolist()} rad/s keeps the loop "
                         f"damped by {imp.nlc_min_damping:g} on this rig")
