"""The run file (HDF5 ``iteration_run``): the complete state after every iteration, for resume."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from plant.signals import TimeHistory

from ._lines import LineMatrix
from ._settings import IterationError

__all__ = ["save_state", "load_state"]

_STATE_ARRAYS = ("U", "U_best", "E_best", "U_prev", "Y_prev", "H", "H0", "Hinv", "beta_line", "DU", "DY",
                 "H_op", "grey_g", "U_pairs", "Y_pairs", "beta_ident", "plate_pairs", "specimen_theta",
                 "servo_phi", "step_dir")


def save_state(path, state: dict[str, Any], settings: dict[str, Any], history: list,
               target: TimeHistory, drive: TimeHistory | None, resp: TimeHistory | None,
               extra_meta: dict[str, Any] | None = None,
               extra_signals: dict[str, TimeHistory] | None = None) -> None:
    """Write the run file; ``extra_meta`` (e.g. the external rig's record of files) goes to its
    metadata beside the state, ``extra_signals`` (e.g. ``drive_aborted``, ``response_aborted``)
    beside its signals."""
    from ..io import write_run

    arrays = {k: state[k] for k in _STATE_ARRAYS if state.get(k) is not None}
    # per-line matrices on the band's lines only: their data, and where they sit on the grid
    line_matrices = {k: [v.k0, v.n_freq] for k, v in arrays.items() if isinstance(v, LineMatrix)}
    arrays.update({k: arrays[k].data for k in line_matrices})
    names = list(target.names)
    err = np.array([[h["error_pct"].get(n, np.nan) for n in names] for h in history]) if history \
        else np.zeros((0, len(names)))
    arrays["rms_error_pct"] = err
    if any(h.get("predicted_error_pct") for h in history):
        # the model's prediction of each drive's error (NaN where it made none)
        arrays["predicted_error_pct"] = np.array([[(h.get("predicted_error_pct") or {}).get(n, np.nan)
                                                   for n in names] for h in history])
    signals = {"target": target}
    if drive is not None:
        signals["drive_final"] = drive
    if resp is not None:
        signals["response_final"] = resp
    signals.update(extra_signals or {})
    meta = {"settings": settings, "history": history,
            "scalars": {k: (None if isinstance(state[k], float) and not math.isfinite(state[k]) else state[k])
                        for k in ("step", "best_err", "best_iter", "k", "n_record", "specimen_used",
                                  "specimen_retired", "min_err", "servo_used") if k in state},
            "done": state.get("done", False), "message": state.get("message", ""),
            "limits_ok": state.get("limits_ok", True), "converged": state.get("converged", False),
            "aborted": state.get("aborted"), "line_matrices": line_matrices}
    if extra_meta:
        meta.update(extra_meta)
    write_run(path, arrays=arrays, signals=signals, meta=meta, force=True)


def load_state(path) -> tuple[dict[str, Any], dict[str, Any], list, TimeHistory | None, TimeHistory | None]:
    from ..io import read_run

    try:
        run = read_run(path)
    except (ValueError, OSError) as exc:
        raise IterationError(f"cannot resume from {path}: {exc}") from None
    st: dict[str, Any] = {k: None for k in _STATE_ARRAYS}
    st.update({k: np.asarray(v) for k, v in run.arrays.items() if k in _STATE_ARRAYS})
    for k, (k0, n_freq) in (run.meta.get("line_matrices") or {}).items():
        if st.get(k) is not None:
            st[k] = LineMatrix(st[k], int(k0), int(n_freq))
    st.update(run.meta.get("scalars", {}))
    for k in ("done", "message", "limits_ok", "converged", "aborted"):
        st[k] = run.meta.get(k)
    return (st, run.meta.get("settings", {}), list(run.meta.get("history", [])),
            run.signals.get("drive_final"), run.signals.get("response_final"))
