"""Interaction between the decentralised load-plate loops: the time-domain RGA (paper Eq 29-32).

From the static equilibrium each actuator's reference is stepped in turn (the smooth step of
Eq 28) with zero reference on the others.  With the integral deviations (Eq 31)
``dy_i(t) = int_0^t (x_pi - x_pi,ss) dtau`` and ``du_j(t) = int_0^t (x_dj - x_dj,ss) dtau`` of the
step on actuator j, ``g_hat_ij(t) = dy_i(t) / du_j(t)`` (Eq 30) and

    RGA(t) = g_hat(t) o (g_hat(t)^-1)^T          (Eq 29, as corrected in DESIGN.md)
    RGA number(t) = sum |RGA(t) - I|             (Eq 32)

A diagonal RGA (number near zero) means each loop barely feels the others.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from plant.channels import CORNERS

from .controllers import Controller
from .references import step_reference
from .rig import Rig

__all__ = ["InteractionResult", "time_domain_rga", "rga_from_integrals", "settle_time"]


@dataclass(frozen=True)
class InteractionResult:
    """Step responses of the four loops and the time-domain RGA.

    Attributes
    ----------
    time : ndarray (n,)
        s, from the start of the runs.
    positions : ndarray (4, 4, n)
        ``positions[j, i]``: plate i's position (m) during the step on actuator j, minus its
        steady state before the step.
    g_hat : ndarray (n, 4, 4)
        Eq 30 (NaN before the step has any integral).
    rga : ndarray (n, 4, 4)
    rga_number : ndarray (n,)
    step_time : float
        Centre t0 of the tanh step (s); its rise (10-90 %) spans t0 +/- 1.1 T.
    """

    time: np.ndarray
    positions: np.ndarray
    g_hat: np.ndarray
    rga: np.ndarray
    rga_number: np.ndarray
    step_time: float
    rise_time: float

    def strongest_coupling(self) -> tuple[str, str, float]:
        """(stepped actuator, most disturbed other actuator, peak |x| ratio) over the record."""
        peak = np.abs(self.positions).max(axis=2)          # (stepped j, plate i)
        best = (0, 1, -1.0)
        for j in range(4):
            for i in range(4):
                if i != j and peak[j, i] / peak[j, j] > best[2]:
                    best = (j, i, peak[j, i] / peak[j, j])
        return CORNERS[best[0]], CORNERS[best[1]], float(best[2])

    @property
    def step_start(self) -> float:
        """Start of the tanh step, t0 - 2T (s)."""
        return self.step_time - 2 * (self.rise_time / 2.2)

    def rga_decay_time(self, threshold: float = 0.1) -> float:
        """Seconds after the step's start (t0 - 2T) until the RGA number stays below ``threshold``."""
        return settle_time(self.time, self.rga_number, threshold, self.step_start)


def settle_time(t: np.ndarray, x: np.ndarray, threshold: float, start: float) -> float:
    """Seconds after ``start`` until |x| stays below ``threshold`` for the rest of the record
    (NaN counts as above): 0 when it never is above after ``start``, inf when it still is at the
    end.  ``t`` and ``x`` are (n,)."""
    bad = np.where(~(np.abs(x) < threshold) & (t >= start))[0]
    if bad.size == 0:
        return 0.0
    k = int(bad[-1]) + 1
    return float(t[k] - start) if k < t.size else float("inf")


def rga_from_integrals(dy: np.ndarray, du: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """g_hat, RGA and RGA number from integral deviations.

    Parameters
    ----------
    dy : ndarray (4, 4, n)
        ``dy[j, i]``: integral deviation of output i during the step on input j.
    du : ndarray (4, n)
        Integral deviation of input j during its own step.
    """
    n = dy.shape[2]
    g = np.full((n, 4, 4), np.nan)
    rga = np.full((n, 4, 4), np.nan)
    num = np.full(n, np.nan)
    scale = np.abs(du).max(axis=1)
    for k in range(n):
        if np.any(np.abs(du[:, k]) <= 1e-9 * scale):
            continue
        gk = (dy[:, :, k] / du[:, k, None]).T             # g[i, j] = dy_i / du_j
        g[k] = gk
        try:
            inv = np.linalg.inv(gk)
        except np.linalg.LinAlgError:
            continue
        rga[k] = gk * inv.T
        num[k] = np.abs(rga[k] - np.eye(4)).sum()
    return g, rga, num


def time_domain_rga(controller: Controller, *, amplitude: float = 0.08, T: float = 0.05,
                    t0: float = 0.25, duration: float = 0.6, rig: Rig | None = None) -> InteractionResult:
    """Step each actuator in turn (Eq 28, ``amplitude`` m, smoothing ``T`` s, centred at ``t0``)
    and compute the time-domain RGA of the four loops (Eq 29-32)."""
    rig = rig or Rig(controller)
    n = int(round(duration * rig.fs))
    dt = 1.0 / rig.fs
    pos = np.empty((4, 4, n))
    dy = np.empty((4, 4, n))
    du = np.empty((4, n))
    for j in range(4):
        ref = step_reference(n, rig.fs, j, amplitude=amplitude, t0=t0, T=T)
        out = rig.simulate(reference=ref).outputs
        xp = np.array([out[f"plate_{c}_pos"] for c in CORNERS])
        xp = xp - xp[:, :1]                                # steady state before the step
        pos[j] = xp
        dy[j] = np.cumsum(xp, axis=1) * dt                 # Eq 31
        du[j] = np.cumsum(ref[j, 0] - ref[j, 0, 0]) * dt
    g, rga, num = rga_from_integrals(dy, du)
    return InteractionResult(np.arange(n) * dt, pos, g, rga, num, t0, 2.2 * T)
