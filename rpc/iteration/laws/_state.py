"""A law's state: one dataclass per law, whose save and restore are derived from its fields.

What a law must remember between drives (and across a ``--resume`` or the external loop's
calls) is the fields of its state class, nothing else: :meth:`LawState.to_record` gives them as
the run file's ``iteration_run`` state (arrays, :class:`~rpc.iteration._lines.LineMatrix`es and
scalars, by field name) and :meth:`LawState.from_record` reads them back, a field the record
lacks (a run file written before it) taking its default.
"""

from __future__ import annotations

import math
from dataclasses import MISSING, dataclass, field, fields
from typing import Any, Mapping

import numpy as np

from .._lines import LineMatrix, as_line_matrix

__all__ = ["LawState", "ClassicState", "ImprovedState"]


def _matrix(**kw: Any) -> Any:
    """A field holding a per-line matrix (read back as a :class:`LineMatrix`)."""
    return field(metadata={"load": as_line_matrix}, **kw)


def _array(**kw: Any) -> Any:
    return field(metadata={"load": lambda v: None if v is None else np.asarray(v)}, **kw)


@dataclass
class LawState:
    """Base of the laws' states (see the module's doc)."""

    def to_record(self) -> dict[str, Any]:
        """The fields by name, as the run file keeps them."""
        return {f.name: getattr(self, f.name) for f in fields(self)}

    @classmethod
    def from_record(cls, record: Mapping[str, Any]):
        """The state saved by :meth:`to_record` (a missing or None value: the field's default)."""
        kw: dict[str, Any] = {}
        for f in fields(cls):
            v = record.get(f.name)
            if v is None:
                if f.default is not MISSING or f.default_factory is not MISSING:
                    continue
            load = f.metadata.get("load")
            kw[f.name] = load(v) if load is not None else _scalar(v, f.type)
        return cls(**kw)


def _scalar(v: Any, kind: Any) -> Any:
    if v is None:
        return None
    if kind in ("float", float):
        return float(v)
    if kind in ("int", int):
        return int(v)
    if kind in ("bool", bool):
        return bool(v)
    return v


@dataclass
class ClassicState(LawState):
    """The classic law's state: the identified FRF on the band's lines ``H0`` (the model in use
    ``H`` is it), its inverse ``Hinv``, the per-line gain and the fixed step (its gain)."""

    H0: LineMatrix = _matrix()
    Hinv: LineMatrix = _matrix()
    beta_line: np.ndarray = _array()
    step: float = 0.5


@dataclass
class ImprovedState(LawState):
    """The improved law's state.

    Attributes
    ----------
    n_record : int
        Samples of the record the law iterates (its grid).
    H0, H, Hinv : LineMatrix
        The identified FRF (smoothed), the grey-box's model ``diag(c) H0`` and its inverse.
    grey_g : ndarray (o, n_freq) or None
        The grey-box's even term.
    beta_line, beta_ident : ndarray (n_freq,)
        The next step's gain per line, and the identification's (its floor).
    step : float
        The next step's size.
    U_best, E_best : ndarray or None
        The base of the next step: its drive spectrum and error (the last accepted drive).
    best_err, best_iter, min_err : float, int, float
        Its mean rms error (%) and iteration; the least mean error accepted so far.
    U_pairs, Y_pairs : LineMatrix (p, n, m) or None
        Every drive played and its band-limited response, on the band's lines.
    plate_pairs : ndarray (p, 4, n) or None
        The plates measured with each pair (the physical model's input).
    step_dir : LineMatrix or None
        The last step's direction (line gain included): the next drive is
        ``U_best + step x step_dir``.
    specimen_theta, servo_phi : ndarray or None
        The physical model's fitted log-scales of the bus and of the servo model.
    servo_used, specimen_used, specimen_retired : bool
        The servo model beat linear plates; the last step was made on the physical model; a
        drive made on it was rejected (the grey-box steps from then on).
    """

    n_record: int
    H0: LineMatrix = _matrix()
    H: LineMatrix = _matrix()
    Hinv: LineMatrix = _matrix()
    beta_line: np.ndarray = _array()
    beta_ident: np.ndarray = _array(default=None)
    step: float = 1.0
    grey_g: np.ndarray | None = _array(default=None)
    U_best: np.ndarray | None = _array(default=None)
    E_best: np.ndarray | None = _array(default=None)
    best_err: float = math.inf
    best_iter: int = 0
    min_err: float = math.inf
    U_pairs: LineMatrix | None = field(default=None)
    Y_pairs: LineMatrix | None = field(default=None)
    plate_pairs: np.ndarray | None = _array(default=None)
    step_dir: LineMatrix | None = field(default=None)
    specimen_theta: np.ndarray | None = _array(default=None)
    servo_phi: np.ndarray | None = _array(default=None)
    servo_used: bool = True
    specimen_used: bool = False
    specimen_retired: bool = False

    def __post_init__(self) -> None:
        if self.beta_ident is None:
            self.beta_ident = np.array(self.beta_line, float)
        if not math.isfinite(self.min_err):     # a run file written before it: the best error
            self.min_err = self.best_err

    @property
    def n_pairs(self) -> int:
        return 0 if self.U_pairs is None else self.U_pairs.data.shape[0]
