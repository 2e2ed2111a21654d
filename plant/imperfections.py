"""Imperfections of a real rig (issue 12), loaded from ``data/realistic.toml``.

:class:`RigImperfections` is the frozen, SI view of the file: the servovalve spool, the control
delay, the controller's feedback transducers (noise and ADC quantisation), the data-acquisition
chain of the measured responses (accelerometer noise, anti-alias filter, ADC) and the oil
temperature, which rises while the rig plays and moves the bulk modulus, the leakage and the
viscous friction.  The helpers here are Python/numpy (the DAQ chain's sample loop compiled with
numba); :class:`innerloop.Rig` applies them.
Every random quantity is drawn from a seeded ``numpy.random.Generator`` (reproducible).
"""

from __future__ import annotations

import functools
import math
import os
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any

import numpy as np
from numba import njit

from .parameters import (ActuatorParameters, ParameterError, _boolean, _four, _fraction, _is_number,
                         _nonnegative, _positive, _positive_int, _read, _meta_name, data_dir, file_hash)

__all__ = ["RIG_NAMES", "DEFAULT_RIG", "RigImperfections", "load_imperfections", "default_imperfections",
           "oil_viscosity", "actuator_at_temperature", "feedback_noise", "feedback_noise_rms",
           "standard_normal_rows", "quantise", "daq_chain", "daq_block",
           "ACC_CHANNEL_UNIT"]

ACC_CHANNEL_UNIT = "m/s^2"   # the DAQ chain acts on the accelerometer channels

RIG_NAMES = ("realistic", "ideal")   # the simulated rigs every command offers (--rig)
DEFAULT_RIG = "realistic"            # the rig a command runs unless told otherwise


def _nonneg_int(v: Any) -> str | None:
    return None if isinstance(v, int) and not isinstance(v, bool) and v >= 0 else "must be an integer >= 0"


def _bits(v: Any) -> str | None:
    return None if isinstance(v, int) and not isinstance(v, bool) and 1 <= v <= 32 else \
        "must be an integer in [1, 32]"


def _slope(v: Any) -> str | None:
    return None if _is_number(v) and -0.05 <= v <= 0.05 else "must be a number in [-0.05, 0.05] 1/K"


def _exponent(v: Any) -> str | None:
    return None if _is_number(v) and -3 <= v <= 3 else "must be a number in [-3, 3]"


def _negative(v: Any) -> str | None:
    return None if _is_number(v) and v < 0 else "must be a negative number"


def _spread(v: Any) -> str | None:
    return None if _is_number(v) and 0 <= v < 0.9 else "must be a relative spread in [0, 0.9)"


def _error(v: Any) -> str | None:
    return None if _is_number(v) and -0.9 < v < 0.9 else "must be a relative error in (-0.9, 0.9)"


def _kdp_unit(v: Any) -> str | None:
    return None if v in KDP_READINGS else f"must be one of {sorted(KDP_READINGS)}"


def _temperature(v: Any) -> str | None:
    return None if _is_number(v) and -20 <= v <= 120 else "must be a temperature in [-20, 120] degC"


_SPEC = {
    "spool": {"enabled": ("", _boolean), "natural_frequency": ("Hz", _positive),
              "damping_ratio": ("", _positive)},
    "delay": {"enabled": ("", _boolean), "samples": ("", _positive_int)},
    "sensors": {"enabled": ("", _boolean), "seed": ("", _nonneg_int), "noise_scale": ("", _nonnegative),
                "lvdt_noise_rms": ("m", _nonnegative), "lvdt_range": ("m", _positive),
                "lvdt_bits": ("", _bits), "pressure_noise_rms": ("Pa", _nonnegative),
                "pressure_range": ("Pa", _positive), "pressure_bits": ("", _bits)},
    "daq": {"enabled": ("", _boolean), "accelerometer_noise_rms": ("m/s^2", _nonnegative),
            "accelerometer_range": ("m/s^2", _positive), "adc_bits": ("", _bits),
            "antialias_order": ("", _nonneg_int), "antialias_cutoff": ("Hz", _positive)},
    "oil": {"enabled": ("", _boolean), "reference_temperature": ("degC", _temperature),
            "initial_temperature": ("degC", _temperature), "final_temperature": ("degC", _temperature),
            "warmup_rate": ("K/s", _nonnegative), "viscosity_40": ("mm^2/s", _positive),
            "viscosity_100": ("mm^2/s", _positive), "bulk_modulus_slope": ("1/K", _slope),
            "viscous_friction_exponent": ("", _exponent), "leakage_exponent": ("", _exponent)},
    "leakage": {"enabled": ("", _boolean), "coefficient": ("m^3/(s*Pa)", _nonnegative)},
    "valve": {"enabled": ("", _boolean), "null_leakage": ("m^3/s", _nonnegative)},
    "nlc": {"poles": ("rad/s", _four(_negative)), "design_min_damping": ("", _fraction),
            "design_min_frequency": ("Hz", _positive), "design_spool_spread": ("", _spread),
            "design_spool_damping_low": ("", _positive), "design_extra_delay": ("", _nonneg_int),
            "design_scale_step": ("", _fraction)},
    "nlc_model": {"enabled": ("", _boolean), "bulk_modulus_error": ("", _error),
                  "rated_flow_error": ("", _error), "moving_mass_error": ("", _error),
                  "viscous_friction_error": ("", _error), "coulomb_friction_error": ("", _error)},
    "pid": {"kdp_unit": ("", _kdp_unit)},
}

# The paper's K_dp (0.004 / 0.005) is printed as "mA/MPa"; these are the readings docs/realistic.md
# compares, as factors from the number in rig.toml (mA/MPa) to mA/MPa.
KDP_READINGS = {"mA/MPa": 1.0, "mA/bar": 10.0, "mA/psi": 1e6 / 6894.757}


@dataclass(frozen=True)
class RigImperfections:
    """The realistic rig's imperfections (``data/realistic.toml``), SI units, temperatures in degC.

    Each group has its switch (``spool``, ``delay``, ``sensors``, ``daq``, ``oil``, ``leakage``);
    :meth:`replace` changes any field, :meth:`none` switches everything off (the ideal rig).
    """

    spool: bool
    spool_natural_frequency: float
    spool_damping_ratio: float
    delay: bool
    delay_samples: int
    sensors: bool
    seed: int
    noise_scale: float
    lvdt_noise_rms: float
    lvdt_range: float
    lvdt_bits: int
    pressure_noise_rms: float
    pressure_range: float
    pressure_bits: int
    daq: bool
    accelerometer_noise_rms: float
    accelerometer_range: float
    adc_bits: int
    antialias_order: int
    antialias_cutoff: float
    oil: bool
    reference_temperature: float
    initial_temperature: float
    final_temperature: float
    warmup_rate: float
    viscosity_40: float
    viscosity_100: float
    bulk_modulus_slope: float
    viscous_friction_exponent: float
    leakage_exponent: float
    leakage: bool
    leakage_coefficient: float
    null_leakage: bool = False
    null_leakage_flow: float = 0.0
    nlc_poles: tuple[float, float, float, float] = (-1000.0, -1000.0, -900.0, -900.0)
    nlc_min_damping: float = 0.1
    nlc_min_frequency: float = 50.0
    nlc_spool_spread: float = 0.2
    nlc_spool_damping_low: float = 0.5
    nlc_extra_delay: int = 1
    nlc_scale_step: float = 0.05
    nlc_model: bool = False
    nlc_model_errors: tuple[tuple[str, float], ...] = ()
    pid_kdp_unit: str = "mA/MPa"
    name: str = ""
    source_file: str = ""
    source_hash: str = ""

    def replace(self, **changes: Any) -> "RigImperfections":
        """A copy with some fields changed; an unknown field raises :class:`ParameterError`."""
        unknown = set(changes) - {f.name for f in fields(self)}
        if unknown:
            raise ParameterError(f"unknown imperfection field(s) {sorted(unknown)}")
        return replace(self, **changes)

    def none(self) -> "RigImperfections":
        """Every imperfection switched off (the rig then runs the ideal kernel path)."""
        return self.replace(spool=False, delay=False, sensors=False, daq=False, oil=False, leakage=False,
                            null_leakage=False)

    @property
    def any(self) -> bool:
        return (self.spool or self.delay or self.sensors or self.daq or self.oil or self.leakage
                or self.null_leakage)

    def valve_underlap(self, act: ActuatorParameters) -> float:
        """Spool underlap (A of net current) giving ``null_leakage_flow`` (m^3/s, supply to return
        through the four edges at null, unloaded: p_b = p_t = (p_s + p_r)/2):
        ``u0 = Q_null / (2 C_v sqrt((p_s - p_r)/2))``; 0 when off."""
        if not self.null_leakage:
            return 0.0
        return self.null_leakage_flow / (2.0 * act.valve_coefficient
                                         * math.sqrt((act.supply_pressure - act.return_pressure) / 2.0))

    @property
    def pid_kdp_factor(self) -> float:
        """Factor from the paper's K_dp number (rig.toml, mA/MPa) to the reading ``pid_kdp_unit``."""
        return KDP_READINGS[self.pid_kdp_unit]

    def nlc_model_actuator(self, act: ActuatorParameters) -> ActuatorParameters | None:
        """The actuator the realistic rig's NLC believes: ``act`` (the plant at the oil's reference
        temperature) with the ``[nlc_model]`` relative errors (model / plant - 1); None when off."""
        if not self.nlc_model:
            return None
        errors = dict(self.nlc_model_errors)
        return act.replace(**{k: getattr(act, k) * (1.0 + e) for k, e in errors.items()},
                           name=f"{act.name} (NLC model: " + ", ".join(
                               f"{k} {e:+.0%}" for k, e in errors.items()) + ")")

    @property
    def lvdt_step(self) -> float:
        """Feedback ADC step of the position transducer (m): range / 2^bits."""
        return self.lvdt_range / 2.0 ** self.lvdt_bits

    @property
    def pressure_step(self) -> float:
        """Feedback ADC step of a pressure transducer (Pa)."""
        return self.pressure_range / 2.0 ** self.pressure_bits

    @property
    def accelerometer_step(self) -> float:
        """DAQ ADC step of an accelerometer channel (m/s^2)."""
        return self.accelerometer_range / 2.0 ** self.adc_bits

    def temperature_after(self, seconds_played: float) -> float:
        """Oil temperature (degC) after ``seconds_played`` of running from the initial one."""
        t = self.initial_temperature + self.warmup_rate * max(seconds_played, 0.0)
        hi = max(self.final_temperature, self.initial_temperature)
        return min(t, hi)

    def summary(self) -> dict[str, Any]:
        """Which imperfections are on (for JSON outputs and result metadata)."""
        return {"spool_hz": self.spool_natural_frequency if self.spool else None,
                "delay_samples": self.delay_samples if self.delay else 0,
                "sensors": self.sensors, "seed": self.seed, "noise_scale": self.noise_scale,
                "daq": self.daq, "oil": self.oil,
                "leakage": self.leakage_coefficient if self.leakage else None,
                "null_leakage": self.null_leakage_flow if self.null_leakage else None,
                "nlc_poles": list(self.nlc_poles), "nlc_model": dict(self.nlc_model_errors) if self.nlc_model else None,
                "pid_kdp_unit": self.pid_kdp_unit,
                "file": self.source_file, "sha256": self.source_hash}


def load_imperfections(path: str | os.PathLike | None = None) -> RigImperfections:
    """Load ``data/realistic.toml`` (or ``path``); unknown or missing keys are refused."""
    path = Path(path) if path is not None else data_dir() / "realistic.toml"
    v = _read(path, _SPEC)
    sp, de, se, dq, oil, lk, nlc, nm = (v[s] for s in ("spool", "delay", "sensors", "daq", "oil", "leakage",
                                                        "nlc", "nlc_model"))
    va = v["valve"]
    if oil["viscosity_100"] >= oil["viscosity_40"]:
        raise ParameterError(f"{path}: [oil] viscosity_100 must be below viscosity_40")
    return RigImperfections(
        spool=sp["enabled"], spool_natural_frequency=float(sp["natural_frequency"]),
        spool_damping_ratio=float(sp["damping_ratio"]),
        delay=de["enabled"], delay_samples=int(de["samples"]),
        sensors=se["enabled"], seed=int(se["seed"]), noise_scale=float(se["noise_scale"]),
        lvdt_noise_rms=float(se["lvdt_noise_rms"]), lvdt_range=float(se["lvdt_range"]),
        lvdt_bits=int(se["lvdt_bits"]), pressure_noise_rms=float(se["pressure_noise_rms"]),
        pressure_range=float(se["pressure_range"]), pressure_bits=int(se["pressure_bits"]),
        daq=dq["enabled"], accelerometer_noise_rms=float(dq["accelerometer_noise_rms"]),
        accelerometer_range=float(dq["accelerometer_range"]), adc_bits=int(dq["adc_bits"]),
        antialias_order=int(dq["antialias_order"]), antialias_cutoff=float(dq["antialias_cutoff"]),
        oil=oil["enabled"], reference_temperature=float(oil["reference_temperature"]),
        initial_temperature=float(oil["initial_temperature"]),
        final_temperature=float(oil["final_temperature"]), warmup_rate=float(oil["warmup_rate"]),
        viscosity_40=float(oil["viscosity_40"]), viscosity_100=float(oil["viscosity_100"]),
        bulk_modulus_slope=float(oil["bulk_modulus_slope"]),
        viscous_friction_exponent=float(oil["viscous_friction_exponent"]),
        leakage_exponent=float(oil["leakage_exponent"]),
        leakage=lk["enabled"], leakage_coefficient=float(lk["coefficient"]),
        null_leakage=va["enabled"], null_leakage_flow=float(va["null_leakage"]),
        nlc_poles=tuple(float(x) for x in nlc["poles"]), nlc_min_damping=float(nlc["design_min_damping"]),
        nlc_min_frequency=float(nlc["design_min_frequency"]),
        nlc_spool_spread=float(nlc["design_spool_spread"]),
        nlc_spool_damping_low=float(nlc["design_spool_damping_low"]),
        nlc_extra_delay=int(nlc["design_extra_delay"]), nlc_scale_step=float(nlc["design_scale_step"]),
        nlc_model=nm["enabled"],
        nlc_model_errors=tuple((k[:-len("_error")], float(x)) for k, x in nm.items() if k != "enabled"),
        pid_kdp_unit=str(v["pid"]["kdp_unit"]),
        name=_meta_name(path), source_file=str(path), source_hash=file_hash(path))


_CACHE: dict[str, RigImperfections] = {}


def default_imperfections() -> RigImperfections:
    """The shipped ``data/realistic.toml`` (loaded once)."""
    if "imp" not in _CACHE:
        _CACHE["imp"] = load_imperfections()
    return _CACHE["imp"]


# --------------------------------------------------------------------------------------------
# Oil temperature
# --------------------------------------------------------------------------------------------
def oil_viscosity(temperature: float, imp: RigImperfections) -> float:
    """Kinematic viscosity (mm^2/s) at ``temperature`` (degC): the Walther equation of ASTM D341,
    ``log10 log10(nu + 0.7) = A - B log10(T_K)``, through the file's 40 and 100 degC points."""
    def ww(nu: float) -> float:
        return math.log10(math.log10(nu + 0.7))
    t1, t2 = math.log10(313.15), math.log10(373.15)
    b = (ww(imp.viscosity_40) - ww(imp.viscosity_100)) / (t2 - t1)
    a = ww(imp.viscosity_40) + b * t1
    return 10.0 ** (10.0 ** (a - b * math.log10(temperature + 273.15))) - 0.7


def actuator_at_temperature(act: ActuatorParameters, imp: RigImperfections, temperature: float
                            ) -> ActuatorParameters:
    """``act`` (valid at the reference temperature) with bulk modulus, leakage and viscous friction
    at ``temperature`` (degC), following the laws of ``[oil]``; ``act`` itself when oil is off."""
    if not imp.oil:
        return act
    ratio = oil_viscosity(temperature, imp) / oil_viscosity(imp.reference_temperature, imp)
    dt = temperature - imp.reference_temperature
    return act.replace(
        bulk_modulus=act.bulk_modulus * (1.0 + imp.bulk_modulus_slope * dt),
        leakage_coefficient=act.leakage_coefficient * ratio ** imp.leakage_exponent,
        viscous_friction=act.viscous_friction * ratio ** imp.viscous_friction_exponent,
        name=f"{act.name} (oil at {temperature:.2f} degC)")


# --------------------------------------------------------------------------------------------
# Noise and quantisation
# --------------------------------------------------------------------------------------------
def quantise(x: np.ndarray | float, step: float) -> np.ndarray | float:
    """Round to the ADC step (mid-tread quantiser); ``step`` 0 returns ``x``."""
    if step <= 0.0:
        return x
    return np.round(np.asarray(x) / step) * step


def feedback_noise(imp: RigImperfections, n: int, rng: np.random.Generator,
                   out: np.ndarray | None = None) -> np.ndarray:
    """Additive noise (n, 4, 3) on what each controller reads: x_p (m), p_b and p_t (Pa).

    White Gaussian at the control rate, ``noise_scale`` x the stated rms; independent per
    transducer.  ``out`` (n, 4, 3), float64 and C-contiguous: drawn into it (a segment's buffer
    reused; the same numbers).
    """
    noise = rng.standard_normal((n, 4, 3), out=out)
    noise *= feedback_noise_rms(imp)
    return noise


def feedback_noise_rms(imp: RigImperfections) -> np.ndarray:
    """The rms (3,) of :func:`feedback_noise` on x_p (m), p_b and p_t (Pa): ``noise_scale`` x the
    stated rms.  The rig's kernel multiplies the standard normal draws by it as it reads them
    (the same products: :func:`feedback_noise`'s numbers)."""
    s = imp.noise_scale
    return np.array([imp.lvdt_noise_rms, imp.pressure_noise_rms, imp.pressure_noise_rms]) * s


def daq_chain(data: np.ndarray, fs: float, imp: RigImperfections, rng: np.random.Generator) -> np.ndarray:
    """The measured-response chain on accelerometer records ``data`` (channels, n) at ``fs``:
    accelerometer noise (white, ``noise_scale`` x rms), the causal Butterworth anti-alias filter
    (as the conditioner's analogue filter does; its initial state is the record's first value, so
    a signal at rest stays at rest), then clipping to the range and ADC quantisation.

    The noise is ``rng.standard_normal(data.shape)``; the chain itself is :func:`daq_block`
    (which the rig calls segment by segment, ``innerloop.Rig.stream``); ``data`` is not changed."""
    x = np.array(data, float, copy=True)
    return daq_block(x, rng.standard_normal(x.shape), fs, imp)[0]


@functools.lru_cache(maxsize=8)
def _antialias_sos(order: int, cutoff: float, fs: float) -> np.ndarray:
    from scipy.signal import butter

    return butter(order, cutoff, fs=fs, output="sos")     # (scipy's sosfilt wants it writeable)


@njit(cache=True)
def standard_normal_rows(rngs, out):
    """``rngs[c].standard_normal(out=out[c])`` for each row c of ``out`` (len(rngs), m): the
    same numbers from the same generators (numba's ``Generator.standard_normal`` is numpy's), a
    quarter faster than numpy's own loop."""
    for c in range(len(rngs)):
        g = rngs[c]
        for k in range(out.shape[1]):
            out[c, k] = g.standard_normal()


@functools.lru_cache(maxsize=8)
def _antialias_zi(order: int, cutoff: float, fs: float) -> np.ndarray:
    """``scipy.signal.sosfilt_zi`` of :func:`_antialias_sos` (n_sections, 2): the state at rest
    per unit input (read only)."""
    from scipy.signal import sosfilt_zi

    zi = sosfilt_zi(_antialias_sos(order, cutoff, fs))
    zi.flags.writeable = False
    return zi


@njit(cache=True, error_model="numpy")
def _daq_rows(x, rows, normals, noise, sos, zi, half, step):
    """:func:`daq_block`'s chain on the rows ``rows`` of ``x`` in place, sample after sample with
    the channels interleaved (each channel's filter recursion is a chain of dependent operations:
    side by side they overlap, 3x faster than ``scipy.signal.sosfilt``'s channel after channel).
    The same operations in the same order as numpy and ``sosfilt`` (transposed direct form II),
    so bit for bit: ``noise`` the accelerometer noise's rms (the normals' scale), ``sos``
    (n_sections, 6) and its state ``zi`` (n_sections, channels, 2, updated), ``half`` the range's
    half, ``step`` the ADC step (0: none).  The range and the ADC in a second pass, row by row
    (their divisions then vectorise)."""
    n_ch = rows.shape[0]
    for k in range(x.shape[1]):
        for c in range(n_ch):
            r = rows[c]
            v = x[r, k] + normals[c, k] * noise
            for q in range(sos.shape[0]):
                xn = v
                v = sos[q, 0] * xn + zi[q, c, 0]
                zi[q, c, 0] = sos[q, 1] * xn - sos[q, 4] * v + zi[q, c, 1]
                zi[q, c, 1] = sos[q, 2] * xn - sos[q, 5] * v
            x[r, k] = v
    for c in range(n_ch):
        row = x[rows[c]]
        for k in range(row.shape[0]):
            v = row[k]
            v = -half if v < -half else (half if v > half else v)      # numpy.clip
            if step > 0.0:
                v = np.rint(v / step) * step
            row[k] = v


def daq_block(x: np.ndarray, normals: np.ndarray, fs: float, imp: RigImperfections,
              state: np.ndarray | None = None, rows: Any = None) -> tuple[np.ndarray, np.ndarray | None]:
    """One block of the measured-response chain (:func:`daq_chain`), in place: ``x`` (channels,
    m, float64, rows contiguous) at ``fs``, its rows ``rows`` (default all) the accelerometer
    records, overwritten; ``normals`` (len(rows), m) standard normal draws for the accelerometer
    noise; ``state`` the anti-alias filter's state (n_sections, len(rows), 2) after the previous
    block (None: the first block, the filter starts at rest at the record's first value).

    Returns ``x`` and the filter state after the block (None without the filter); blocks fed in
    order give the whole record's chain sample for sample.  The numbers are those of the numpy
    chain: noise ``normals * (rms * noise_scale)`` added, ``scipy.signal.sosfilt`` from
    ``state``, ``numpy.clip`` to the range, ``numpy.round(x / step) * step`` (:func:`_daq_rows`).
    """
    rows = np.arange(x.shape[0]) if rows is None else np.asarray(rows, np.int64)
    zf = None
    sos = np.zeros((0, 6))
    zi = np.zeros((0, rows.size, 2))
    if imp.antialias_order > 0 and imp.antialias_cutoff < 0.5 * fs:
        sos = _antialias_sos(imp.antialias_order, float(imp.antialias_cutoff), float(fs))
        if state is None:
            if not x.shape[1]:
                return x, None
            first = x[rows, 0] + normals[:, 0] * (imp.accelerometer_noise_rms * imp.noise_scale)
            state = _antialias_zi(imp.antialias_order, float(imp.antialias_cutoff), float(fs))[:, None, :] \
                * first[None, :, None]           # (sections, channels, 2): at rest at the first reading
        zi = zf = np.array(state, float)         # a copy: the caller's state is not changed
    step = imp.accelerometer_step
    _daq_rows(x, rows, normals, float(imp.accelerometer_noise_rms * imp.noise_scale), sos, zi,
              0.5 * imp.accelerometer_range, float(step) if step > 0.0 else 0.0)
    return x, zf
