"""Drive iteration (time waveform replication, MTS "RPC") on the simulated four-post rig.

One call, :func:`iterate`, finds the four load-plate drives that make the rig reproduce a target's
responses (default: the four spindle vertical accelerations), frequency by frequency over the whole
record, with either

- ``method="classic"``: ``u0 = H+ yt``, ``u_{k+1} = u_k + beta H+ (yt - y_k)``, with a
  Tikhonov-regularised inverse per line and a fixed gain; or
- ``method="improved"``: a per-line gain from the FRF's nonlinear distortion and coherence, a
  stronger Tikhonov term, a regularised re-estimation of the FRF from the (du, dy) pairs the
  iterations produce, a step that grows while the error falls, and back-off (halve the step,
  restart from the best drive) when the error grows.

Every drive is checked against the limits before it is played (:data:`LIMITS`); a drive over a
limit is never played nor written, the run stops with ``limits_ok=False``.  State is saved after
each iteration (atomic HDF5 ``iteration_run``), and ``resume=True`` continues from it with results
identical to an uninterrupted run.  See docs/iteration.md.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from plant.channels import CORNERS, SPINDLE_CHANNELS, drive_channels
from plant.parameters import default_rig_settings

from plant.signals import TimeHistory, resample_history
from plant.errors import ToolkitError

__all__ = ["IterationResult", "IterationError", "iterate", "check_drive", "metrics",
           "prepare_target", "LIMITS", "FS", "DAMAGE_EXPONENTS"]

FS = 1024.0                       # Hz: the rate the iteration works at
MIN_FS = 256.0                    # a target below this is refused (band up to 50 Hz needs margin)
MIN_DURATION = 2.0                # s
DAMAGE_EXPONENTS = (3, 5, 8)
_L = default_rig_settings().drive_limits       # data/rig.toml [drive_limits], reasons there
LIMITS = {
    "stroke_fraction": _L.stroke_fraction,          # peak |x_d| / half stroke
    "velocity_mps": _L.command_velocity,            # peak |dx_d/dt| of the command
    "acceleration_mps2": _L.command_acceleration,   # peak |d2x_d/dt2| of the command
    "current_fraction": _L.current_fraction,        # max |valve current| / rated, after the run
}
CLASSIC_TIKHONOV = 1e-3           # lambda / sigma_max per line (classic)
IMPROVED_TIKHONOV = 1e-2          # lambda / sigma_max per line (improved)
IMPROVED_STEP_GROWTH = 1.5        # step x this after an accepted iteration ...
IMPROVED_STEP_MAX = 1.0           # ... up to this
UPDATE_HALF_WIDTH = 0             # lines either side pooled when re-estimating H from (du, dy)
PRIOR_WEIGHT = 0.1                # weight of the identified H0 against the (du, dy) data

Progress = Callable[[str], None]
Simulate = Callable[[TimeHistory], TimeHistory]


class IterationError(ToolkitError, ValueError):
    """Bad input to the iteration (target, channels, FRF, options, state file)."""


@dataclass(frozen=True)
class IterationResult:
    """Outcome of :func:`iterate`.

    ``history`` has one dict per drive played (iteration 1 is ``u0``): ``iteration``,
    ``error_pct`` (channel -> rms error % of target rms, in band), ``psd_error_pct``,
    ``peak_error_pct``, ``damage_ratio`` (channel -> {"m3", "m5", "m8"}: achieved/target),
    ``max_error_pct``, ``step``, ``accepted``, ``limits`` and ``max_current_a``.
    """

    converged: bool
    iterations: int
    method: str
    controller: str
    history: list[dict[str, Any]]
    drive: TimeHistory | None
    responses: TimeHistory | None
    limits_ok: bool
    message: str
    channels: tuple[str, ...] = ()
    meta: dict[str, Any] = field(default_factory=dict)

    def summary(self) -> dict[str, Any]:
        """JSON summary (names scripts rely on: converged, iterations, method, controller,
        history[].error_pct, limits_ok)."""
        return {"converged": self.converged, "iterations": self.iterations, "method": self.method,
                "controller": self.controller, "limits_ok": self.limits_ok, "message": self.message,
                "channels": list(self.channels), "history": self.history,
                **{k: v for k, v in self.meta.items() if k in ("gain", "tol_pct", "band_hz",
                                                                "max_iter", "limits", "run_time_s")}}


# -- target ------------------------------------------------------------------------------------
def prepare_target(target: TimeHistory, channels: Sequence[str] | None = None) -> TimeHistory:
    """Check a target and bring it to :data:`FS`: finite, fs >= 256 Hz (resampled otherwise),
    >= 2 s, known channels, spindle channels in m/s^2.  Raises :class:`IterationError`."""
    if not isinstance(target, TimeHistory):
        raise IterationError(f"target must be a TimeHistory, got {type(target).__name__}")
    chans = tuple(SPINDLE_CHANNELS if channels is None else channels)
    if not chans:
        raise IterationError("no response channels given")
    if len(set(chans)) != len(chans):
        raise IterationError("response channels must be unique")
    missing = [c for c in chans if c not in target.names]
    if missing:
        raise IterationError(f"unknown channel(s) {', '.join(missing)}; the target has "
                             f"{', '.join(target.names)}")
    sel = target.select(chans)
    if not np.all(np.isfinite(sel.data)):
        bad = [n for n, row in zip(sel.names, sel.data) if not np.all(np.isfinite(row))]
        raise IterationError(f"target has NaN or infinite samples in {', '.join(bad)}")
    for name, unit in zip(sel.names, sel.units):
        if name.endswith("_acc") and name.startswith(("spindle_", "body_")) and not name.startswith(
                ("body_pitch", "body_roll")):
            if unit.replace(" ", "") not in ("m/s^2", "m/s2", "m/s**2"):
                raise IterationError(f"channel {name} is in {unit!r}; expected m/s^2")
    if sel.fs < MIN_FS:
        raise IterationError(f"target sample rate {sel.fs:g} Hz is below {MIN_FS:g} Hz")
    if sel.duration < MIN_DURATION:
        raise IterationError(f"target is {sel.duration:.2f} s long; at least {MIN_DURATION:g} s needed")
    if sel.fs != FS:
        try:
            sel = resample_history(sel, FS)
        except ValueError as exc:
            raise IterationError(str(exc)) from None
    return sel


# -- limits and metrics ------------------------------------------------------------------------
def check_drive(drive: np.ndarray, fs: float, half_stroke: float,
                limits: Mapping[str, float] | None = None) -> dict[str, Any]:
    """Peak position, velocity and acceleration of a drive (4, n) against ``limits``
    (default :data:`LIMITS`)."""
    from plant.drive import drive_peaks

    L = dict(LIMITS, **(limits or {}))
    pos, vel, acc = drive_peaks(drive, fs)
    lim = {"position_m": L["stroke_fraction"] * half_stroke,
           "velocity_mps": L["velocity_mps"], "acceleration_mps2": L["acceleration_mps2"]}
    over = []
    for key, val in (("position_m", pos), ("velocity_mps", vel), ("acceleration_mps2", acc)):
        for c, v in zip(CORNERS, val):
            if v > lim[key]:
                over.append(f"{key.split('_')[0]} {c} {v:.4g} > {lim[key]:.4g} {key.split('_')[1]}")
    return {"peak_position_m": pos.tolist(), "peak_velocity_mps": vel.tolist(),
            "peak_acceleration_mps2": acc.tolist(), "limits": lim, "ok": not over, "over": over}


def _damage(x: np.ndarray) -> np.ndarray:
    import rainflow

    cyc = np.asarray(rainflow.count_cycles(x), float).reshape(-1, 2)
    return np.array([np.sum(cyc[:, 1] * cyc[:, 0] ** m) for m in DAMAGE_EXPONENTS])


def _welch(x: np.ndarray, fs: float) -> tuple[np.ndarray, np.ndarray]:
    from scipy.signal import welch

    nper = min(x.shape[-1], int(4 * fs))
    return welch(x, fs=fs, nperseg=nper, axis=-1)


def metrics(y_band: np.ndarray, yt_band: np.ndarray, names: Sequence[str], fs: float,
            band: tuple[float, float], target_cache: dict[str, Any] | None = None) -> dict[str, Any]:
    """Per-channel metrics of band-limited responses against the band-limited target.

    rms error % of target rms (Eq 34 style), PSD error % (Euclidean norm over the band of the
    Welch PSD difference, relative to the target PSD's norm), peak error % (peak |y| minus peak
    |yt|, relative), pseudo-damage ratio achieved/target (rainflow, D = sum n S^m, m = 3, 5, 8).
    """
    tc = target_cache if target_cache is not None else {}
    if "rms" not in tc:
        tc["rms"] = np.sqrt(np.mean(yt_band ** 2, axis=1))
        f, p = _welch(yt_band, fs)
        tc["fmask"] = (f >= band[0]) & (f <= band[1])
        tc["psd"] = p[:, tc["fmask"]]
        tc["peak"] = np.max(np.abs(yt_band), axis=1)
        tc["damage"] = np.array([_damage(row) for row in yt_band])
    e = y_band - yt_band
    rms = 100 * np.sqrt(np.mean(e ** 2, axis=1)) / np.maximum(tc["rms"], 1e-300)
    _, p = _welch(y_band, fs)
    p = p[:, tc["fmask"]]
    psd = 100 * np.linalg.norm(p - tc["psd"], axis=1) / np.maximum(np.linalg.norm(tc["psd"], axis=1), 1e-300)
    peak = 100 * (np.max(np.abs(y_band), axis=1) - tc["peak"]) / np.maximum(tc["peak"], 1e-300)
    dmg = np.array([_damage(row) for row in y_band]) / np.maximum(tc["damage"], 1e-300)
    return {"error_pct": {n: float(v) for n, v in zip(names, rms)},
            "psd_error_pct": {n: float(v) for n, v in zip(names, psd)},
            "peak_error_pct": {n: float(v) for n, v in zip(names, peak)},
            "damage_ratio": {n: {f"m{m}": float(d[j]) for j, m in enumerate(DAMAGE_EXPONENTS)}
                             for n, d in zip(names, dmg)},
            "max_error_pct": float(np.max(rms)), "mean_error_pct": float(np.mean(rms))}


# -- FRF on the record's grid and its inverse ------------------------------------------------
def _frf_parts(frf: Any) -> dict[str, Any]:
    """freq, H, names and quality arrays from a FrequencyResponse, FRFData or FRF file path."""
    if isinstance(frf, (str, Path)):
        from .io import read_frf

        frf = read_frf(frf)
    if hasattr(frf, "extras"):      # rpc.io.FRFData
        ex = frf.extras
        n_real = frf.meta.get("n_realisations") or (frf.meta.get("estimation") or {}).get("n_realisations")
        return {"freq": np.asarray(frf.freq), "H": np.asarray(frf.H), "inputs": tuple(frf.input_names),
                "outputs": tuple(frf.output_names), "mcoh": ex.get("multiple_coherence"),
                "dist": ex.get("distortion_var"), "n_real": int(n_real or 1)}
    return {"freq": np.asarray(frf.freq), "H": np.asarray(frf.H), "inputs": tuple(frf.input_names),
            "outputs": tuple(frf.output_names), "mcoh": frf.multiple_coherence,
            "dist": frf.distortion_var, "n_real": int(getattr(frf, "n_realisations", None) or 1)}


def _interp(freq: np.ndarray, values: np.ndarray, f: np.ndarray, inb: np.ndarray) -> np.ndarray:
    """Linear interpolation along the last axis onto ``f[inb]`` (zero elsewhere)."""
    shape = values.shape[:-1]
    flat = values.reshape(-1, values.shape[-1])
    out = np.zeros((flat.shape[0], f.size), dtype=values.dtype)
    for j, row in enumerate(flat):
        if np.iscomplexobj(row):
            out[j, inb] = np.interp(f[inb], freq, row.real) + 1j * np.interp(f[inb], freq, row.imag)
        else:
            out[j, inb] = np.interp(f[inb], freq, row)
    return out.reshape(shape + (f.size,))


def _tikhonov_inverse(H: np.ndarray, rel: float, w: np.ndarray) -> np.ndarray:
    """Weighted, Tikhonov-regularised pseudo-inverse per line: (W H)+_lambda W, H (o, i, f)."""
    A = np.moveaxis(H * w[:, None, None], -1, 0)           # (f, o, i)
    U, s, Vh = np.linalg.svd(A, full_matrices=False)
    lam = rel * s[:, :1]
    sinv = np.where(s > 0, s / (s ** 2 + lam ** 2 + 1e-300), 0.0)
    inv = np.einsum("fji,fj,fkj->fik", Vh.conj(), sinv, U.conj())   # V diag U^H: (f, i, o)
    return np.moveaxis(inv * w[None, None, :], 0, -1)      # (i, o, f)


def _apply(M: np.ndarray, X: np.ndarray) -> np.ndarray:
    return np.einsum("ijk,jk->ik", M, X)


# -- the rig as a simulate callable ----------------------------------------------------------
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


# -- state ---------------------------------------------------------------------------------------
_STATE_ARRAYS = ("U", "U_best", "E_best", "U_prev", "Y_prev", "H", "H0", "Hinv", "beta_line", "DU", "DY")


def _save_state(path, state: dict[str, Any], settings: dict[str, Any], history: list,
                target: TimeHistory, drive: TimeHistory | None, resp: TimeHistory | None) -> None:
    from .io import write_run

    arrays = {k: state[k] for k in _STATE_ARRAYS if state.get(k) is not None}
    names = list(target.names)
    err = np.array([[h["error_pct"].get(n, np.nan) for n in names] for h in history]) if history \
        else np.zeros((0, len(names)))
    arrays["rms_error_pct"] = err
    signals = {"target": target}
    if drive is not None:
        signals["drive_final"] = drive
    if resp is not None:
        signals["response_final"] = resp
    meta = {"settings": settings, "history": history,
            "scalars": {k: (None if isinstance(state[k], float) and not math.isfinite(state[k]) else state[k])
                        for k in ("step", "best_err", "best_iter", "k") if k in state},
            "done": state.get("done", False), "message": state.get("message", ""),
            "limits_ok": state.get("limits_ok", True), "converged": state.get("converged", False)}
    write_run(path, arrays=arrays, signals=signals, meta=meta, force=True)


def _load_state(path) -> tuple[dict[str, Any], dict[str, Any], list, TimeHistory | None, TimeHistory | None]:
    from .io import read_run

    try:
        run = read_run(path)
    except (ValueError, OSError) as exc:
        raise IterationError(f"cannot resume from {path}: {exc}") from None
    st: dict[str, Any] = {k: None for k in _STATE_ARRAYS}
    st.update({k: np.asarray(v) for k, v in run.arrays.items() if k in _STATE_ARRAYS})
    st.update(run.meta.get("scalars", {}))
    for k in ("done", "message", "limits_ok", "converged"):
        st[k] = run.meta.get(k)
    return (st, run.meta.get("settings", {}), list(run.meta.get("history", [])),
            run.signals.get("drive_final"), run.signals.get("response_final"))


# -- the iteration -------------------------------------------------------------------------------
def iterate(target: TimeHistory, *, controller: Any = "nlc", frf: Any = None, method: str = "classic",
            gain: float = 0.5, tol_pct: float = 2.0, max_iter: int = 10,
            band: tuple[float, float] = (0.5, 50.0), channels: Sequence[str] | None = None,
            weights: Sequence[float] | Mapping[str, float] | None = None,
            state_path: str | Path | None = None, resume: bool = False,
            progress: Progress | None = None, simulate: Simulate | None = None,
            identify_target: str | Path | None = None, half_stroke: float | None = None,
            rated_current: float | None = None,
            limits: Mapping[str, float] | None = None) -> IterationResult:
    """Iterate the four drives until the chosen responses match ``target`` (see module doc).

    Parameters
    ----------
    target : TimeHistory
        Target responses (any fs >= 256 Hz: resampled to 1024 Hz), at least 2 s.
    controller : "nlc", "pid" or an :class:`innerloop.Rig`
        Inner loop of the rig (ignored for the physics when ``simulate`` is given).  A ``Rig`` is
        played as built (its gains, bus, actuator, NLC model); the run records its controller's
        name ("nlc"/"pid").
    frf : FrequencyResponse, rpc.io.FRFData or path, optional
        Drives -> responses FRF.  None: identify the rig first (``identify_target``, a target
        file, shapes the excitation with its ``wheel_inputs``).
    method : "classic" or "improved"
    gain : float
        beta (classic) or the starting and maximum per-line gain (improved).
    tol_pct : float
        Converged when every channel's rms error (% of target rms, in band) is <= this.
    max_iter : int
        Drives played at most (u0 is iteration 1).
    channels : response channels (default the four spindle accelerations); more than four is a
        least-squares problem (weighted pseudo-inverse).
    weights : per-channel weights of the least-squares inverse (sequence or name -> weight).
    state_path : HDF5 run file written atomically after every iteration; ``resume=True`` continues
        from it (identical results to an uninterrupted run).
    simulate : callable drive TimeHistory (4, n) -> responses TimeHistory (names include
        ``channels``); default the rig.  ``meta['max_current_a']`` is checked if present.
    half_stroke, rated_current : override the rig's values (for a custom ``simulate``).
    limits : overrides of :data:`LIMITS` (keys stroke_fraction, velocity_mps,
        acceleration_mps2, current_fraction).
    """
    say = progress or (lambda m: None)
    bad_keys = set(limits or {}) - set(LIMITS)
    if bad_keys:
        raise IterationError(f"unknown limit(s) {', '.join(sorted(bad_keys))}; known: {', '.join(LIMITS)}")
    lims = {k: float(v) for k, v in dict(LIMITS, **(limits or {})).items()}
    t_start = time.perf_counter()
    method = str(method).strip().lower()
    if method not in ("classic", "improved"):
        raise IterationError(f"unknown method {method!r}; choose classic or improved")
    rig_obj = None
    if not isinstance(controller, str):
        from innerloop import Rig

        if not isinstance(controller, Rig):
            raise IterationError(f"controller must be 'nlc', 'pid' or a Rig, got {type(controller).__name__}")
        rig_obj, controller = controller, controller.controller.name
    controller = str(controller).strip().lower()
    if simulate is None and rig_obj is None and controller not in ("nlc", "pid"):
        raise IterationError(f"unknown controller {controller!r}; choose nlc or pid")
    if not (0 < gain < 2):
        raise IterationError(f"gain {gain:g} must be in (0, 2)")
    if max_iter < 1:
        raise IterationError("max_iter must be >= 1")
    band = (float(band[0]), float(band[1]))
    if not 0 < band[0] < band[1] < FS / 2:
        raise IterationError(f"band {band[0]:g}-{band[1]:g} Hz must satisfy 0 < low < high < {FS / 2:g}")
    yt_th = prepare_target(target, channels)
    chans = yt_th.names
    n_out = len(chans)
    if weights is None:
        w = np.ones(n_out)
    elif isinstance(weights, Mapping):
        w = np.array([float(weights.get(c, 1.0)) for c in chans])
    else:
        w = np.asarray(weights, float)
        if w.shape != (n_out,):
            raise IterationError(f"{w.size} weights for {n_out} channels")
    if np.any(~np.isfinite(w)) or np.any(w <= 0):
        raise IterationError("weights must be positive and finite")

    rig = None
    if simulate is None:
        simulate, rig = rig_simulator(rig_obj if rig_obj is not None else controller, chans)
    if half_stroke is None:
        half_stroke = rig.actuator.half_stroke if rig is not None else 0.125
    if rated_current is None:
        rated_current = rig.actuator.rated_current if rig is not None else 9e-3

    fs, n = FS, yt_th.n_samples
    f = np.fft.rfftfreq(n, 1 / fs)
    inb = (f >= band[0]) & (f <= band[1])
    Yt = np.fft.rfft(yt_th.data, axis=1)
    Yt[:, ~inb] = 0
    yt_band = np.fft.irfft(Yt, n=n, axis=1)
    tcache: dict[str, Any] = {}

    settings = {"method": method, "controller": controller, "gain": float(gain), "tol_pct": float(tol_pct),
                "band_hz": list(band), "channels": list(chans), "weights": w.tolist(), "n_samples": int(n),
                "fs": fs, "limits": lims, "half_stroke_m": float(half_stroke),
                "rated_current_a": float(rated_current)}

    history: list[dict[str, Any]] = []
    drive_th = resp_th = None
    if resume:
        if state_path is None or not Path(state_path).exists():
            raise IterationError(f"nothing to resume: {state_path} does not exist")
        st, saved, history, drive_th, resp_th = _load_state(state_path)
        for key in ("method", "controller", "gain", "tol_pct", "band_hz", "channels", "n_samples"):
            if saved.get(key) != settings[key]:
                raise IterationError(f"cannot resume: the state file has {key}={saved.get(key)!r}, "
                                     f"this run {settings[key]!r}")
        state = dict(st)
        state["step"] = float(state["step"])
        state["best_err"] = math.inf if state.get("best_err") is None else float(state["best_err"])
        state["best_iter"], state["k"] = int(state["best_iter"]), int(state["k"])
        say(f"resuming after iteration {state['k']} from {state_path}")
    else:
        parts = _frf_parts(frf) if frf is not None else None
        if parts is None:
            from .identify import identify_rig

            say(f"identifying the rig ({controller}) ...")
            ident = identify_rig(rig if rig is not None else controller, target=identify_target, excitation="multisine",
                                 band=band, responses=chans, seed=0, progress=say)
            parts = _frf_parts(ident.frf)
        missing = [c for c in chans if c not in parts["outputs"]]
        if missing:
            raise IterationError(f"the FRF has no response channel(s) {', '.join(missing)}")
        if len(parts["inputs"]) != 4:
            raise IterationError(f"the FRF has {len(parts['inputs'])} inputs; the rig has 4 drives")
        rows = [parts["outputs"].index(c) for c in chans]
        fq = parts["freq"]
        if fq[0] > band[0] + 1e-9 or fq[-1] < band[1] - 1e-9:
            say(f"warning: the FRF covers {fq[0]:g}-{fq[-1]:g} Hz, not the whole band")
        inb_frf = inb & (f >= fq[0]) & (f <= fq[-1])
        H0 = _interp(fq, parts["H"][rows], f, inb_frf)
        # per-line gain (improved): nonlinear distortion relative to the BLA, and coherence
        beta_line = np.where(inb_frf, 1.0, 0.0)
        if method == "improved":
            if parts["dist"] is not None:
                dist = _interp(fq, parts["n_real"] * parts["dist"][rows], f, inb_frf).sum(axis=(0, 1))
                g2 = (np.abs(H0) ** 2).sum(axis=(0, 1))
                beta_line = beta_line / (1.0 + dist / np.maximum(g2, 1e-300))
            if parts["mcoh"] is not None:
                mc = _interp(fq, np.clip(parts["mcoh"][rows], 0, 1), f, inb_frf).min(axis=0)
                beta_line = beta_line * mc
        rel = CLASSIC_TIKHONOV if method == "classic" else IMPROVED_TIKHONOV
        Hinv = _tikhonov_inverse(H0, rel, w)
        U0 = _apply(Hinv, Yt)
        state = {"U": U0, "U_best": None, "E_best": None, "U_prev": None, "Y_prev": None,
                 "H": H0.copy(), "H0": H0, "Hinv": Hinv, "beta_line": beta_line, "DU": None, "DY": None,
                 "step": float(gain), "best_err": math.inf, "best_iter": 0, "k": 0,
                 "done": False, "limits_ok": True, "converged": False, "message": ""}
    Hinv = state["Hinv"]
    beta_line = state["beta_line"]
    rel = CLASSIC_TIKHONOV if method == "classic" else IMPROVED_TIKHONOV

    converged = bool(state.get("converged")) if resume else False
    limits_ok = bool(state.get("limits_ok", True)) if resume else True
    message = str(state.get("message") or "")
    if resume and state.get("done") and (converged or not limits_ok):
        return _result(converged, history, method, controller, drive_th, resp_th, limits_ok,
                       message, chans, settings, t_start, max_iter)

    while state["k"] < max_iter:
        k = state["k"] + 1
        U = state["U"]
        u = np.fft.irfft(U, n=n, axis=1)
        chk = check_drive(u, fs, half_stroke, lims)
        if not chk["ok"]:
            limits_ok = False
            message = (f"iteration {k}: drive not played, over the limit: " + "; ".join(chk["over"]))
            say(message)
            break
        d_th = TimeHistory(u, fs, drive_channels(), ("m",) * 4)
        try:
            out = simulate(d_th)
        except Exception as exc:          # RigLimitError and friends: stop, say where and when
            if type(exc).__name__ != "RigLimitError":
                raise
            limits_ok = False
            message = f"iteration {k}: the rig left its envelope: {exc}"
            say(message)
            break
        if out.fs != fs:
            out = resample_history(out, fs)
        y = out.select(chans).data
        if y.shape[1] < n:
            y = np.hstack([y, np.repeat(y[:, -1:], n - y.shape[1], axis=1)])
        y = y[:, :n]
        imax = out.meta.get("max_current_a")
        Y = np.fft.rfft(y, axis=1)
        Y[:, ~inb] = 0
        E = Yt - Y
        y_band = np.fft.irfft(Y, n=n, axis=1)
        m = metrics(y_band, yt_band, chans, fs, band, tcache)
        entry = {"iteration": k, **m, "step": float(state["step"]), "accepted": True,
                 "limits": {kk: chk[kk] for kk in ("peak_position_m", "peak_velocity_mps",
                                                   "peak_acceleration_mps2")},
                 "max_current_a": None if imax is None else [float(v) for v in imax]}
        entry["current_saturated"] = bool(imax is not None and max(imax) >= 0.999 * rated_current)
        cur_ok = imax is None or max(imax) <= lims["current_fraction"] * rated_current * (1 + 1e-9)
        err = m["mean_error_pct"]
        prev_th = (drive_th, resp_th)
        drive_th = d_th
        resp_th = TimeHistory(y, fs, chans, yt_th.units)
        line = " ".join(f"{c}={v:.2f}%" for c, v in m["error_pct"].items())
        if imax is not None:
            line += f" max|i| {max(imax) * 1e3:.2f} mA" + (" (saturated)" if entry["current_saturated"] else "")

        if method == "classic":
            state["U"] = U + gain * beta_line * _apply(Hinv, E)
        else:
            if err <= state["best_err"]:
                # accepted: update the model from this pair, grow the step
                if state["U_prev"] is not None:
                    H = _update_frf(state, U - state["U_prev"], Y - state["Y_prev"], inb)
                    state["H"] = H
                    Hinv = _tikhonov_inverse(H, rel, w)
                    state["Hinv"] = Hinv
                    if k > 1:
                        state["step"] = min(IMPROVED_STEP_MAX, state["step"] * IMPROVED_STEP_GROWTH)
                state["U_prev"], state["Y_prev"] = U, Y
                state["U_best"], state["E_best"] = U, E
                state["best_err"], state["best_iter"] = err, k
            else:
                # diverging: back off to the best drive with half the step
                entry["accepted"] = False
                drive_th, resp_th = prev_th       # the result is the best drive played, never a rejected one
                state["step"] = 0.5 * state["step"]
                line += f" (error grew: back to iteration {state['best_iter']}, step {state['step']:.3g})"
            entry["step_next"] = float(state["step"])
            state["U"] = state["U_best"] + state["step"] * beta_line * _apply(Hinv, state["E_best"])
        history.append(entry)
        state["k"] = k
        say(f"iteration {k}: {line}")
        if not cur_ok:
            limits_ok = False
            message = (f"iteration {k}: valve current {max(imax) * 1e3:.2f} mA reached the rated "
                       f"{rated_current * 1e3:g} mA (saturated); stopped")
            say(message)
            break
        if m["max_error_pct"] <= tol_pct:
            converged = True
            message = f"converged in {k} iterations: max rms error {m['max_error_pct']:.2f} % <= {tol_pct:g} %"
            break
        if state_path is not None:
            state.update(converged=False, limits_ok=True, done=False, message="")
            _save_state(state_path, state, settings, history, yt_th, drive_th, resp_th)
    if not message:
        last = history[-1]["max_error_pct"] if history else float("nan")
        message = f"not converged after {state['k']} iterations: max rms error {last:.2f} % > {tol_pct:g} %"
    if method == "improved" and history and not converged and not history[-1]["accepted"]:
        message += f" (result: the best drive, iteration {state['best_iter']})"
    if state_path is not None:
        state.update(converged=converged, limits_ok=limits_ok, done=True, message=message)
        _save_state(state_path, state, settings, history, yt_th, drive_th, resp_th)
    return _result(converged, history, method, controller, drive_th, resp_th, limits_ok, message,
                   chans, settings, t_start, max_iter)


def _result(converged, history, method, controller, drive_th, resp_th, limits_ok, message, chans,
            settings, t_start, max_iter) -> IterationResult:
    meta = {"gain": settings["gain"], "tol_pct": settings["tol_pct"], "band_hz": settings["band_hz"],
            "max_iter": int(max_iter), "limits": settings["limits"],
            "run_time_s": time.perf_counter() - t_start}
    return IterationResult(converged=bool(converged), iterations=len(history), method=method,
                           controller=controller, history=history, drive=drive_th, responses=resp_th,
                           limits_ok=bool(limits_ok), message=message, channels=tuple(chans), meta=meta)


def _update_frf(state: dict[str, Any], dU: np.ndarray, dY: np.ndarray, inb: np.ndarray) -> np.ndarray:
    """Re-estimate H per line from all (du, dy) pairs so far, pooled over +-UPDATE_HALF_WIDTH
    neighbouring lines, regularised towards the identified H0:

        H = (sum dy du^H + mu H0) (sum du du^H + mu I)^-1,   mu = trace(sum du du^H) / n_in,

    i.e. the prior counts as much as the data.  Lines out of band keep H0."""
    DU = dU[None] if state.get("DU") is None else np.concatenate([state["DU"], dU[None]])
    DY = dY[None] if state.get("DY") is None else np.concatenate([state["DY"], dY[None]])
    state["DU"], state["DY"] = DU, DY
    H0 = state["H0"]
    n_in = H0.shape[1]
    Syu = np.einsum("pof,pif->foi", DY, DU.conj())     # (f, o, i)
    Suu = np.einsum("pjf,pif->fji", DU, DU.conj())                        # (f, i, i)
    kern = np.ones(2 * UPDATE_HALF_WIDTH + 1)
    from scipy.ndimage import convolve1d

    Syu = convolve1d(Syu.real, kern, axis=0, mode="constant") + 1j * convolve1d(Syu.imag, kern, axis=0, mode="constant")
    Suu = convolve1d(Suu.real, kern, axis=0, mode="constant") + 1j * convolve1d(Suu.imag, kern, axis=0, mode="constant")
    mu = PRIOR_WEIGHT * np.real(np.trace(Suu, axis1=1, axis2=2)) / n_in
    mu = np.maximum(mu, 1e-300)
    H0f = np.moveaxis(H0, -1, 0)
    A = Suu + mu[:, None, None] * np.eye(n_in)
    B = Syu + mu[:, None, None] * H0f
    Hf = np.linalg.solve(np.swapaxes(A, 1, 2), np.swapaxes(B, 1, 2))     # solve H A = B
    Hf = np.swapaxes(Hf, 1, 2)
    H = np.moveaxis(Hf, 0, -1)
    H[:, :, ~inb] = 0
    return H
