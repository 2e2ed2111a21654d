"""The :class:`FrequencyResponse` result object.

Shapes follow the toolkit convention (frequency last): ``H`` is
``(n_out, n_in, n_freq)``, ``multiple_coherence`` is ``(n_out, n_freq)``,
``freq`` is in Hz.  See ``docs/identification.md``.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any, Literal, Mapping, Sequence

import numpy as np
from numpy.typing import ArrayLike

from ._errors import IdentificationError

if TYPE_CHECKING:
    import control

__all__ = ["FrequencyResponse"]

Band = tuple[float, float]

#: Keys written by :meth:`FrequencyResponse.to_arrays` (optional ones may be absent).
_REQUIRED_KEYS = ("freq", "H", "input_names", "output_names", "input_units", "output_units")
_OPTIONAL_ARRAY_KEYS = ("coherence", "multiple_coherence", "noise_var", "distortion_var")


def _names(value: Sequence[str], what: str, n: int) -> tuple[str, ...]:
    if isinstance(value, str):
        raise IdentificationError(f"{what} must be a sequence of str, got the single string {value!r}")
    out = tuple(str(v) for v in value)
    if len(out) != n:
        raise IdentificationError(f"{what} has {len(out)} entries for {n} channels: {out}")
    return out


def _optional(value: ArrayLike | None, shape: tuple[int, ...], what: str) -> np.ndarray | None:
    if value is None:
        return None
    arr = np.asarray(value, dtype=float)
    if arr.shape != shape:
        raise IdentificationError(f"{what} has shape {arr.shape}, expected {shape}")
    arr = arr.copy()
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True)
class FrequencyResponse:
    """A nonparametric MIMO frequency response estimate with its quality measures.

    Parameters
    ----------
    freq : ndarray, shape (n_freq,)
        Frequencies in Hz, strictly increasing, >= 0.
    H : ndarray of complex, shape (n_out, n_in, n_freq)
        Frequency response; ``H[o, i, k]`` maps input ``i`` to output ``o`` at
        ``freq[k]``, in ``output_units[o] / input_units[i]``.
    input_names, input_units : sequence of str, length n_in
        Names and units of the inputs (drives), e.g. ``"xd_FL"``, ``"m"``.
    output_names, output_units : sequence of str, length n_out
        Names and units of the outputs (responses), e.g. ``"spindle_FL_acc"``, ``"m/s^2"``.
    coherence : ndarray, shape (n_out, n_in, n_freq), optional
        Ordinary coherence, 0..1 (dimensionless).
    multiple_coherence : ndarray, shape (n_out, n_freq), optional
        Multiple coherence of each output with all inputs, 0..1.
    noise_var : ndarray, shape (n_out, n_in, n_freq), optional
        Variance of the estimate ``H`` due to noise, in ``(output_unit/input_unit)**2``.
    distortion_var : ndarray, shape (n_out, n_in, n_freq), optional
        Variance of the estimate ``H`` due to stochastic nonlinear distortion
        (Best Linear Approximation only), same unit as ``noise_var``.
    estimator : str
        ``"H1"``, ``"H2"``, ``"Hv"`` or ``"BLA"``.
    n_realisations : int, optional
        Number of multisine realisations behind ``noise_var`` and
        ``distortion_var`` (needed to scale the variance of the estimate to the
        level of the nonlinear distortion itself, see :meth:`distortion_level_db`).
    meta : mapping
        Free-form record of how the estimate was made (segment length, window,
        number of averages, periods, ...).

    Notes
    -----
    Arrays are stored read-only.  Build modified copies with
    :func:`dataclasses.replace` or the slicing methods.

    Attributes
    ----------
    n_outputs, n_inputs, n_freq : int
        The shape of ``H``.

    Examples
    --------
    >>> import numpy as np
    >>> f = np.linspace(1.0, 50.0, 50)
    >>> frf = FrequencyResponse(f, np.ones((4, 4, 50), complex), ("xd_FL", "xd_FR", "xd_RR", "xd_RL"),
    ...                         ("m",) * 4, ("a", "b", "c", "d"), ("m/s^2",) * 4, estimator="H1")
    >>> frf.n_outputs, frf.n_inputs, frf.n_freq
    (4, 4, 50)
    """

    freq: np.ndarray
    H: np.ndarray
    input_names: tuple[str, ...]
    input_units: tuple[str, ...]
    output_names: tuple[str, ...]
    output_units: tuple[str, ...]
    coherence: np.ndarray | None = None
    multiple_coherence: np.ndarray | None = None
    noise_var: np.ndarray | None = None
    distortion_var: np.ndarray | None = None
    estimator: str = "H1"
    n_realisations: int | None = None
    meta: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        freq = np.asarray(self.freq, dtype=float)
        H = np.asarray(self.H, dtype=complex)
        if freq.ndim != 1 or freq.size == 0:
            raise IdentificationError(f"freq must be a non-empty 1-D array in Hz, got shape {freq.shape}")
        if not np.all(np.isfinite(freq)) or freq[0] < 0 or np.any(np.diff(freq) <= 0):
            raise IdentificationError(f"freq must be finite, >= 0 and strictly increasing, got {freq[:5]}...")
        if H.ndim != 3 or H.shape[2] != freq.size:
            raise IdentificationError(
                f"H must have shape (n_out, n_in, n_freq={freq.size}), got {H.shape}")
        n_out, n_in, nf = H.shape
        object.__setattr__(self, "input_names", _names(self.input_names, "input_names", n_in))
        object.__setattr__(self, "input_units", _names(self.input_units, "input_units", n_in))
        object.__setattr__(self, "output_names", _names(self.output_names, "output_names", n_out))
        object.__setattr__(self, "output_units", _names(self.output_units, "output_units", n_out))
        for names, what in ((self.input_names, "input_names"), (self.output_names, "output_names")):
            if len(set(names)) != len(names):
                raise IdentificationError(f"duplicate {what}: {names}")
        freq = freq.copy()
        freq.setflags(write=False)
        H = H.copy()
        H.setflags(write=False)
        object.__setattr__(self, "freq", freq)
        object.__setattr__(self, "H", H)
        object.__setattr__(self, "coherence", _optional(self.coherence, H.shape, "coherence"))
        object.__setattr__(self, "multiple_coherence",
                           _optional(self.multiple_coherence, (n_out, nf), "multiple_coherence"))
        object.__setattr__(self, "noise_var", _optional(self.noise_var, H.shape, "noise_var"))
        object.__setattr__(self, "distortion_var",
                           _optional(self.distortion_var, H.shape, "distortion_var"))
        if self.n_realisations is not None:
            m = int(self.n_realisations)
            if m < 1:
                raise IdentificationError(f"n_realisations={self.n_realisations!r} must be >= 1")
            object.__setattr__(self, "n_realisations", m)
        object.__setattr__(self, "estimator", str(self.estimator))
        object.__setattr__(self, "meta", dict(self.meta))

    # -- shape and naming -------------------------------------------------
    @property
    def n_inputs(self) -> int:
        return self.H.shape[1]

    @property
    def n_outputs(self) -> int:
        return self.H.shape[0]

    @property
    def n_freq(self) -> int:
        return self.freq.size

    @property
    def n_out(self) -> int:
        """Same as :attr:`n_outputs` (the FRF file schema's name)."""
        return self.H.shape[0]

    @property
    def n_in(self) -> int:
        """Same as :attr:`n_inputs` (the FRF file schema's name)."""
        return self.H.shape[1]

    @property
    def extras(self) -> dict[str, np.ndarray]:
        """The optional quality arrays that are set, by name (``coherence``,
        ``multiple_coherence``, ``noise_var``, ``distortion_var``, in that order): the optional
        datasets of an FRF file."""
        return {k: getattr(self, k) for k in _OPTIONAL_ARRAY_KEYS if getattr(self, k) is not None}

    @property
    def units(self) -> tuple[tuple[str, ...], ...]:
        """Unit of each ``H[o, i]`` as ``"output_unit/(input_unit)"``, nested (n_out, n_in)."""
        return tuple(tuple(f"{uo}/({ui})" for ui in self.input_units) for uo in self.output_units)

    def input_index(self, name: str) -> int:
        """Position of input ``name``; raises KeyError naming the known inputs."""
        try:
            return self.input_names.index(name)
        except ValueError:
            raise KeyError(f"unknown input {name!r}; known: {', '.join(self.input_names)}") from None

    def output_index(self, name: str) -> int:
        """Position of output ``name``; raises KeyError naming the known outputs."""
        try:
            return self.output_names.index(name)
        except ValueError:
            raise KeyError(f"unknown output {name!r}; known: {', '.join(self.output_names)}") from None

    def response(self, output: str, input: str) -> np.ndarray:
        """``H`` of one named pair, shape (n_freq,), in output_unit/input_unit."""
        return self.H[self.output_index(output), self.input_index(input)]

    # -- slicing and interpolation ---------------------------------------
    def _band_mask(self, band: Band | None) -> np.ndarray:
        if band is None:
            return np.ones(self.n_freq, dtype=bool)
        try:
            f_lo, f_hi = (float(b) for b in band)
        except (TypeError, ValueError):
            raise IdentificationError(f"band={band!r} must be a pair (f_lo, f_hi) in Hz") from None
        if not f_lo <= f_hi:
            raise IdentificationError(f"band={band!r}: f_lo must not exceed f_hi")
        mask = (self.freq >= f_lo) & (self.freq <= f_hi)
        if not mask.any():
            raise IdentificationError(
                f"band={band!r} Hz holds no frequency line "
                f"(estimate covers {self.freq[0]:g}..{self.freq[-1]:g} Hz)")
        return mask

    def band(self, f_lo: float, f_hi: float) -> "FrequencyResponse":
        """The lines with ``f_lo <= freq <= f_hi`` (Hz, inclusive) as a new object."""
        m = self._band_mask((f_lo, f_hi))

        def cut(a: np.ndarray | None) -> np.ndarray | None:
            return None if a is None else a[..., m]

        return replace(self, freq=self.freq[m], H=self.H[..., m], coherence=cut(self.coherence),
                       multiple_coherence=cut(self.multiple_coherence),
                       noise_var=cut(self.noise_var), distortion_var=cut(self.distortion_var))

    def at(self, freq: ArrayLike) -> np.ndarray:
        """``H`` linearly interpolated (real and imaginary parts) at ``freq``.

        Parameters
        ----------
        freq : float or array_like, shape (m,)
            Frequencies in Hz inside ``[self.freq[0], self.freq[-1]]``.

        Returns
        -------
        ndarray of complex, shape (n_out, n_in) for a scalar, else (n_out, n_in, m)
        """
        f = np.asarray(freq, dtype=float)
        scalar = f.ndim == 0
        f = np.atleast_1d(f)
        if f.ndim != 1:
            raise IdentificationError(f"freq must be a scalar or 1-D, got shape {f.shape}")
        lo, hi = self.freq[0], self.freq[-1]
        if np.any(~np.isfinite(f)) or np.any(f < lo) or np.any(f > hi):
            bad = f[~((f >= lo) & (f <= hi))][:3]
            raise IdentificationError(f"freq {bad} Hz outside the estimate's range {lo:g}..{hi:g} Hz")
        if self.n_freq == 1:
            out = np.repeat(self.H, f.size, axis=2)
        else:
            j = np.clip(np.searchsorted(self.freq, f, side="right") - 1, 0, self.n_freq - 2)
            w = (f - self.freq[j]) / (self.freq[j + 1] - self.freq[j])
            out = self.H[..., j] * (1.0 - w) + self.H[..., j + 1] * w
        return out[..., 0] if scalar else out

    # -- quality summaries -----------------------------------------------
    def multiple_coherence_min(self, band: Band | None = None) -> np.ndarray:
        """Smallest multiple coherence of each output over ``band`` (Hz), shape (n_out,)."""
        if self.multiple_coherence is None:
            raise IdentificationError(f"this {self.estimator} estimate carries no multiple coherence")
        return self.multiple_coherence[:, self._band_mask(band)].min(axis=1)

    def distortion_level_db(self) -> np.ndarray:
        """Level of the stochastic nonlinear distortion relative to ``|H|``, in dB.

        ``10 log10(M * distortion_var / |H|**2)``, shape (n_out, n_in, n_freq),
        where ``M`` is ``n_realisations``: ``M * distortion_var`` is the variance
        of the stochastic nonlinear contribution ``G_S`` of one realisation, a
        property of the system at this excitation level that does not shrink
        with more realisations.  Lines without distortion give ``-inf``.
        """
        ratio = self._distortion_ratio()
        with np.errstate(divide="ignore"):
            return 10.0 * np.log10(ratio)

    def _distortion_ratio(self) -> np.ndarray:
        if self.distortion_var is None or self.n_realisations is None:
            raise IdentificationError(
                f"this {self.estimator} estimate carries no nonlinear-distortion variance "
                "(use a multisine Best Linear Approximation, estimate_bla)")
        mag2 = np.abs(self.H) ** 2
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = self.n_realisations * self.distortion_var / mag2
        return np.where(mag2 > 0, ratio, np.inf)

    def distortion_db(self, band: Band | None = None, *,
                      average: Literal["power", "db"] = "power") -> np.ndarray:
        """Stochastic nonlinear distortion level of each output over ``band``, dB re. the BLA.

        With ``M = n_realisations``, per line ``k`` and output ``o`` the nonlinear
        power is ``S_o(k) = sum_i M * distortion_var[o, i, k]`` and the linear power
        ``B_o(k) = sum_i |H[o, i, k]|**2`` (for equal input spectra these are the
        output's distortion and BLA contributions at that line).

        Parameters
        ----------
        band : (float, float), optional
            ``(f_lo, f_hi)`` in Hz (inclusive); default all lines.
        average : {"power", "db"}, default "power"
            ``"power"``: ``10 log10(sum_k S_o / sum_k B_o)``, the share of the
            output's in-band response that is nonlinear distortion (linear-power
            weighted mean of the per-line ratios).  ``"db"``: the arithmetic mean
            over the lines of ``10 log10(S_o / B_o)``, where a line without
            detectable distortion counts at its noise floor
            ``sum_i M * noise_var[o, i, k]``.

        Returns
        -------
        ndarray, shape (n_out,)
            dB; ``-inf`` (``"power"``) when no distortion is detected in the band.
        """
        m = self._band_mask(band)
        self._distortion_ratio()  # validates availability
        M = self.n_realisations
        S = M * self.distortion_var[..., m].sum(axis=1)
        B = (np.abs(self.H[..., m]) ** 2).sum(axis=1)
        with np.errstate(divide="ignore", invalid="ignore"):
            if average == "power":
                return 10.0 * np.log10(S.sum(axis=1) / B.sum(axis=1))
            if average == "db":
                if self.noise_var is None:
                    raise IdentificationError("average='db' needs noise_var for the noise floor")
                floor = M * self.noise_var[..., m].sum(axis=1)
                return (10.0 * np.log10(np.maximum(S, floor) / B)).mean(axis=1)
        raise IdentificationError(f"average={average!r} must be 'power' or 'db'")

    # -- interchange -------------------------------------------------------
    def to_control(self) -> "control.FrequencyResponseData":
        """The estimate as a python-control ``FrequencyResponseData``.

        ``omega = 2*pi*freq`` in rad/s (python-control's convention); the response
        keeps the shape (outputs, inputs, frequencies); the channel names become the
        system's input and output labels.  Quality measures are not carried over.
        """
        import control

        return control.FrequencyResponseData(
            np.array(self.H), 2.0 * np.pi * self.freq,
            inputs=list(self.input_names), outputs=list(self.output_names))

    @classmethod
    def from_control(cls, sys: Any, *, input_units: Sequence[str], output_units: Sequence[str],
                     estimator: str = "H1") -> "FrequencyResponse":
        """Build from a python-control ``FrequencyResponseData`` (omega in rad/s).

        The system's input and output labels become the channel names.
        """
        import control

        if not isinstance(sys, control.FrequencyResponseData):
            raise IdentificationError(f"sys must be a control.FrequencyResponseData, got {type(sys).__name__}")
        return cls(freq=np.asarray(sys.omega) / (2.0 * np.pi), H=np.asarray(sys.frdata),
                   input_names=tuple(sys.input_labels), input_units=tuple(input_units),
                   output_names=tuple(sys.output_labels), output_units=tuple(output_units),
                   estimator=estimator)

    def to_arrays(self) -> dict[str, Any]:
        """Plain arrays and string lists for a file writer.

        Keys: ``freq`` (n_freq,) Hz, ``H`` (n_out, n_in, n_freq) complex,
        ``coherence``, ``multiple_coherence``, ``noise_var``, ``distortion_var``
        (present only when not ``None``), ``input_names``, ``output_names``,
        ``input_units``, ``output_units`` (lists of str), ``estimator`` (str) and,
        for a BLA, ``n_realisations`` (int).  ``meta`` is not included.
        """
        out: dict[str, Any] = {"freq": np.array(self.freq), "H": np.array(self.H)}
        for key in _OPTIONAL_ARRAY_KEYS:
            val = getattr(self, key)
            if val is not None:
                out[key] = np.array(val)
        out["input_names"] = list(self.input_names)
        out["output_names"] = list(self.output_names)
        out["input_units"] = list(self.input_units)
        out["output_units"] = list(self.output_units)
        out["estimator"] = self.estimator
        if self.n_realisations is not None:
            out["n_realisations"] = self.n_realisations
        return out

    @classmethod
    def from_arrays(cls, arrays: Mapping[str, Any], *, meta: Mapping[str, Any] | None = None
                    ) -> "FrequencyResponse":
        """Inverse of :meth:`to_arrays`; unknown keys are refused.

        String entries may be ``str`` or ``bytes`` (as h5py returns them).
        """
        known = set(_REQUIRED_KEYS) | set(_OPTIONAL_ARRAY_KEYS) | {"estimator", "n_realisations"}
        unknown = sorted(set(arrays) - known)
        if unknown:
            raise IdentificationError(f"unknown keys {unknown}; known: {sorted(known)}")
        missing = [k for k in _REQUIRED_KEYS if k not in arrays]
        if missing:
            raise IdentificationError(f"missing keys {missing}")

        def text(v: Any) -> str:
            return v.decode() if isinstance(v, (bytes, np.bytes_)) else str(v)

        def texts(v: Any) -> tuple[str, ...]:
            return tuple(text(s) for s in np.asarray(v, dtype=object).ravel())

        n_real = arrays.get("n_realisations")
        return cls(
            freq=np.asarray(arrays["freq"]), H=np.asarray(arrays["H"]),
            input_names=texts(arrays["input_names"]), input_units=texts(arrays["input_units"]),
            output_names=texts(arrays["output_names"]), output_units=texts(arrays["output_units"]),
            coherence=arrays.get("coherence"), multiple_coherence=arrays.get("multiple_coherence"),
            noise_var=arrays.get("noise_var"), distortion_var=arrays.get("distortion_var"),
            estimator=text(arrays.get("estimator", "H1")),
            n_realisations=None if n_real is None else int(n_real),
            meta={} if meta is None else meta)
