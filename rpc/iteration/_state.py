"""The run file (HDF5 ``iteration_run``): the complete state after every iteration, for resume."""

from __future__ import annotations

import math
import re
from typing import Any, Mapping, Sequence

import numpy as np

from plant.signals import TimeHistory

from ._lines import LineMatrix
from ._settings import IterationError

__all__ = ["save_state", "load_state", "played_name", "is_played", "PLAYED_DTYPE"]

#: the run's own entries of the saved state (the law's are its state's fields); ``rig_state`` is
#: what the simulated rig carries between runs (:meth:`innerloop.Rig.carried_state`; None: no
#: rig in this process, or a run file written before it was kept)
_RUN_META = ("done", "message", "limits_ok", "converged", "aborted", "rig_state")
#: arrays a run file keeps beside the state that are not part of it
_DERIVED_ARRAYS = ("rms_error_pct", "predicted_error_pct")
#: the run's record of each drive played, beside its state: ``/arrays/response_NNN`` (the
#: measured responses of drive NNN, the run's channels, (n_channels, n) on the whole record at the
#: run's rate) and ``/arrays/drive_NNN`` (the drive as played, (4, n) m), in float32 (half the
#: bytes; 7 significant digits, far below any transducer's resolution); their layout in the meta
#: ``played``.  Written once per drive and carried from one save to the next by HDF5 (never
#: read back into memory), not part of the state a resume reads.
PLAYED_DTYPE = np.float32
_PLAYED_RE = re.compile(r"^(response|drive)_(\d{3,})$")


def played_name(kind: str, k: int) -> str:
    """The array of drive ``k``'s record: ``kind`` "response" or "drive" (``response_001``)."""
    return f"{kind}_{int(k):03d}"


def is_played(name: str) -> bool:
    """Whether ``name`` is an array of the run's record of a drive played (:func:`played_name`)."""
    return _PLAYED_RE.match(name) is not None


def _is_array(v: Any) -> bool:
    return isinstance(v, (np.ndarray, LineMatrix))


def save_state(path, state: dict[str, Any], settings: dict[str, Any], history: list,
               target: TimeHistory, drive: TimeHistory | None, resp: TimeHistory | None,
               extra_meta: dict[str, Any] | None = None,
               extra_signals: dict[str, TimeHistory] | None = None,
               played: Mapping[str, np.ndarray] | None = None,
               carry: tuple[Any, Sequence[str]] | None = None,
               played_layout: dict[str, Any] | None = None) -> None:
    """Write the run file: ``state`` the run's entries (``U``, ``k`` and :data:`_RUN_META`) and
    the law's state's fields (arrays and per-line matrices as datasets, the rest as scalars; None
    is not written); ``extra_meta`` (e.g. the external rig's record of files) goes to its metadata
    beside the state, ``extra_signals`` (e.g. ``drive_aborted``, ``response_aborted``) beside its
    signals.  The record of each drive played (:data:`PLAYED_DTYPE`): ``played`` the new arrays
    (name -> array, :func:`played_name`), ``carry`` = (file, names) those already written, copied
    from that run file; ``played_layout`` their layout (meta ``played``)."""
    from ..io import write_run

    arrays = {k: v for k, v in state.items() if _is_array(v)}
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
    scalars = {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in state.items()
               if k not in _RUN_META and v is not None and not _is_array(v)}
    meta = {"settings": settings, "history": history, "scalars": scalars,
            "done": state.get("done", False), "message": state.get("message", ""),
            "limits_ok": state.get("limits_ok", True), "converged": state.get("converged", False),
            "aborted": state.get("aborted"), "line_matrices": line_matrices,
            "rig_state": state.get("rig_state")}
    if extra_meta:
        meta.update(extra_meta)
    carry_from, carried = carry if carry else (None, ())
    if played or carried:
        arrays.update({k: np.asarray(v, PLAYED_DTYPE) for k, v in (played or {}).items()})
        meta["played"] = dict(played_layout or {}, dtype=np.dtype(PLAYED_DTYPE).name)
    write_run(path, arrays=arrays, signals=signals, meta=meta, force=True, carry_from=carry_from,
              carry=tuple(carried))


def load_state(path) -> tuple[dict[str, Any], dict[str, Any], list, TimeHistory | None, TimeHistory | None]:
    """The saved state (arrays, per-line matrices, scalars and :data:`_RUN_META` by name, and
    ``content_sha256``, the file's checked SHA-256, None when it has none), the settings, the
    history, the result's drive and responses of the run file ``path``.  A file whose content
    does not match its SHA-256 is refused (:func:`rpc.io.read_run`).  The record of each drive
    played is not read: its arrays' names are ``played_arrays`` of the state."""
    from ..io import read_run

    try:
        run = read_run(path, skip_arrays=is_played)
    except (ValueError, OSError) as exc:
        why = str(exc)          # a file error names the file: say it once
        pre = f"{getattr(exc, 'path', None)}: "
        why = why[len(pre):] if getattr(exc, "path", None) is not None and why.startswith(pre) else why
        raise IterationError(f"cannot resume from {path}: {why}") from None
    st: dict[str, Any] = {k: np.asarray(v) for k, v in run.arrays.items() if k not in _DERIVED_ARRAYS}
    for k, (k0, n_freq) in (run.meta.get("line_matrices") or {}).items():
        if st.get(k) is not None:
            st[k] = LineMatrix(st[k], int(k0), int(n_freq))
    st.update(run.meta.get("scalars", {}))
    for k in _RUN_META:
        st[k] = run.meta.get(k)
    st["content_sha256"] = run.sha256
    st["played_arrays"] = run.skipped
    return (st, run.meta.get("settings", {}), list(run.meta.get("history", [])),
            run.signals.get("drive_final"), run.signals.get("response_final"))
