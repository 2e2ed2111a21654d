"""The simulated loop: the engine (:mod:`rpc.iteration._engine`) with the rig played in-process."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any, Mapping, Sequence

from innerloop import RigAbortError, RigLimitError
from plant.signals import TimeHistory

from ._engine import IterationEngine, Progress
from ._fingerprint import check_resume, frf_sha256, input_fingerprint, nothing_to_resume
from ._records import IterationResult
from ._rig import Simulate, rig_simulator
from ._preplay import check_recorded
from ._settings import IterationError, IterationSettings, PlaySafety
from .models import ServoModel

if TYPE_CHECKING:
    from ..targets import Target

__all__ = ["iterate"]


def iterate(target: TimeHistory, settings: IterationSettings | None = None, *, controller: Any = "nlc",
            frf: Any = None, method: str | None = None, gain: float | None = None,
            tol_pct: float | None = None, max_iter: int | None = None,
            band: tuple[float, float] | None = None, channels: Sequence[str] | None = None,
            weights: Sequence[float] | Mapping[str, float] | None = None,
            state_path: str | Path | None = None, resume: bool = False,
            progress: Progress | None = None, simulate: Simulate | None = None,
            identify_target: "str | Path | Target | None" = None, half_stroke: float | None = None,
            rated_current: float | None = None,
            limits: Mapping[str, float] | None = None,
            taper_s: float | None = None, safety: "PlaySafety | None" = None,
            rig: str | None = None) -> IterationResult:
    """Iterate the four drives until the chosen responses match ``target`` (see the package doc).

    Parameters
    ----------
    target : TimeHistory
        Target responses (any fs >= 256 Hz: resampled to 1024 Hz), at least 2 s.
    settings : IterationSettings, optional
        Method, gain, tolerance, max_iter, band, channels, weights and limits, checked.  Instead
        of it, give those as keywords (defaults: classic, gain 0.5, tol 2 %, 10 iterations,
        0.5-50 Hz, the spindle accelerations, unit weights, :data:`LIMITS`); not both.
    controller : "nlc", "pid" or an :class:`innerloop.Rig`
        Inner loop of the rig (ignored for the physics when ``simulate`` is given).  A name builds
        the rig ``rig`` with that inner loop as the rig tunes it (:func:`innerloop.make_rig`); a
        ``Rig`` is played as built (its gains, bus, actuator, NLC model); the run records its
        controller's name ("nlc"/"pid").
    rig : "realistic" or "ideal", optional
        The simulated rig a controller name builds (default ``plant.imperfections.DEFAULT_RIG``,
        the realistic rig, as every command); not with a ``Rig``.
    frf : identification.FrequencyResponse, optional
        Drives -> responses FRF (a file: :func:`rpc.io.read_frf`).  None: identify the rig first
        (``identify_target``, a target file or :class:`~rpc.targets.Target`, shapes the excitation
        with its ``wheel_inputs``).
    method : "classic" or "improved"
    gain : float in (0, 2)
        Classic: ``u_{k+1} = u_k + gain * beta_line * H+ e_k`` with ``beta_line = 1`` in band.
        Improved: not used (recorded with the settings); the law's step starts at a full step on
        its model (:class:`LawSettings` ``improved_step_max``), halves on back-off and is
        multiplied per line by ``beta_line`` <= 1.
    tol_pct : float
        Converged when every channel's rms error (% of target rms, in band) is <= this.
    max_iter : int
        Drives played at most (u0 is iteration 1).
    channels : response channels (default the four spindle accelerations); more than four is a
        least-squares problem (weighted pseudo-inverse).
    weights : per-channel weights of the least-squares inverse (sequence or name -> weight).
    state_path : HDF5 run file written atomically after every iteration; ``resume=True`` continues
        from it (identical results to an uninterrupted run on the ideal rig).
    simulate : callable drive TimeHistory (4, n) -> responses TimeHistory (names include
        ``channels``); default the rig.  ``meta['max_current_a']`` is checked if present.  A
        callable with ``checks_abort = True`` takes ``abort=`` and has the rig check the abort
        levels as the default does (a wrapper of :func:`rig_simulator`'s callable).
    half_stroke, rated_current : the actuator's half stroke (m) and rated valve current (A) for
        the limits: the rig's by default; required with a custom ``simulate`` unless
        ``controller`` is a ``Rig``.
    limits : overrides of :data:`LIMITS`.
    taper_s : lead-in/lead-out taper in s (default 1.0, 0 = off): every drive played starts and
        ends at rest, the metrics are on the target's span (see :class:`IterationSettings`).
    safety : :class:`rpc.iteration.PlaySafety`: the pre-play refusal and the abort levels.  A
        drive that aborts stops the run (status ABORTED, :attr:`IterationResult.abort`; the run
        file keeps the earlier iterations and the aborted record; ``resume`` plays it again).

    Returns
    -------
    IterationResult

    Examples
    --------
    >>> from rpc import read_target, iterate
    >>> target = read_target("road_response.h5")                          # doctest: +SKIP
    >>> res = iterate(target.responses, controller="pid", method="improved")  # doctest: +SKIP
    >>> res.status, res.iterations                                         # doctest: +SKIP
    (<IterationStatus.CONVERGED: 'converged'>, 2)
    """
    cfg = IterationSettings.from_options(settings, method=method, gain=gain, tol_pct=tol_pct,
                                         max_iter=max_iter, band=band, channels=channels,
                                         weights=weights, limits=limits, taper_s=taper_s,
                                         safety=safety)
    rig_obj, controller = _rig_of(controller, rig, simulate)
    # the rig checks the abort levels itself, sample by sample: the default simulate, or a wrapper
    # of it that says it forwards ``abort=`` to the rig (``simulate.checks_abort = True``)
    own_rig = simulate is None or bool(getattr(simulate, "checks_abort", False))
    if rig_obj is not None:
        half_stroke = rig_obj.actuator.half_stroke if half_stroke is None else half_stroke
        rated_current = rig_obj.actuator.rated_current if rated_current is None else rated_current
    elif half_stroke is None or rated_current is None:
        raise IterationError("with a custom simulate and no Rig, give half_stroke (m) and "
                             "rated_current (A): the limits depend on them")
    engine = IterationEngine.prepare(target, cfg, controller, half_stroke, rated_current, rig_obj,
                                     progress)
    run = engine.run
    if simulate is None:     # the physical model needs the plates measured: the rig records them
        simulate, _ = rig_simulator(rig_obj, run.chans, plates=engine.nominal is not None)
    engine.settings_record["inputs"] = input_fingerprint(run.target, frf, rig_obj, controller,
                                                         half_stroke, rated_current)
    # the lab's model of its inner loop, for the toolkit's rigs (a custom simulate: none)
    if engine.nominal is not None and rig_obj is not None and own_rig:
        engine.servo = ServoModel.of_rig(rig_obj)
    if resume:
        if state_path is None or not Path(state_path).exists():
            raise IterationError(f"nothing to resume: {state_path} does not exist")
        st = engine.resume(state_path, check_resume)
        if st.get("aborted"):                 # replay the drive that aborted (levels may differ now)
            engine.replay_abort()
        engine.say(f"resuming after iteration {engine.k_done} from {state_path}")
        why = nothing_to_resume(st, engine.k_done, cfg.max_iter)
        if why:
            engine.message = why
            engine.say(why)
            return engine.result(controller)
    else:
        if frf is None:
            from ..identify import identify_rig

            engine.say(f"identifying the rig ({controller}) ...")
            frf = identify_rig(rig_obj, target=identify_target, excitation="multisine",
                               band=cfg.band, responses=run.chans, seed=0, progress=engine.say).frf
            engine.settings_record["inputs"]["frf_sha256"] = frf_sha256(frf)
        engine.start(frf)
    _play(engine, simulate, own_rig, state_path)
    engine.finish()
    engine.save(state_path, done=True)
    return engine.result(controller)


def _rig_of(controller: Any, rig: str | None, simulate: Any) -> tuple[Any, str]:
    """The rig a run plays (None with a custom ``simulate`` and a controller name) and the
    controller's name."""
    from innerloop import Rig, make_rig
    from plant.imperfections import DEFAULT_RIG
    from plant.parameters import ParameterError

    if not isinstance(controller, str):
        if not isinstance(controller, Rig):
            raise IterationError(f"controller must be 'nlc', 'pid' or a Rig, got {type(controller).__name__}")
        if rig is not None:
            raise IterationError("give a controller name with rig=, or a Rig without it")
        return controller, controller.controller.name
    name = controller.strip().lower()
    if simulate is not None:
        return None, name
    if name not in ("nlc", "pid"):
        raise IterationError(f"unknown controller {name!r}; choose nlc or pid")
    try:                   # the inner loop as the rig tunes it, as every command builds it
        return make_rig(name, DEFAULT_RIG if rig is None else rig), name
    except ParameterError as exc:
        raise IterationError(str(exc)) from None


def _play(engine: IterationEngine, simulate: Simulate, own_rig: bool, state_path) -> None:
    """Play drives on the simulated rig until the run converges, stops or runs out of drives."""
    run, cfg = engine.run, engine.cfg
    while engine.k_done < cfg.max_iter:
        planned = engine.plan(engine.k_done + 1)
        if planned.refusal:
            engine.stopped(planned.refusal)
            return
        d_th = planned.history(run)
        try:
            out = simulate(d_th, abort=run.abort) if own_rig and run.abort else simulate(d_th)
            if not own_rig and run.abort:   # a rig that does not check: its response, afterwards
                check_recorded(run, out)
        except RigAbortError as exc:          # stopped gracefully: the rig ramped down to rest
            engine.aborted(planned.k, d_th, exc)
            return
        except RigLimitError as exc:          # stop, say where and when
            engine.stopped(f"iteration {planned.k}: the rig left its envelope: {exc}")
            return
        engine.measure(planned, out, d_th)
        if engine.status is not None:
            return
        engine.save(state_path, done=False)
