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
            rig: str | None = None, bus: Any = None, accept: Any = None) -> IterationResult:
    """Iterate the four drives until the chosen responses match ``target`` (see the package doc).

    Parameters
    ----------
    target : TimeHistory
        Target responses (any fs >= 256 Hz: resampled to 1024 Hz), at least 2 s.
    settings : IterationSettings, optional
        Method, gain, tolerance, max_iter, band, channels, weights, limits, taper and safety,
        checked; or give those as the keywords of the same names (not both).
    controller : "nlc", "pid" or innerloop.Rig
        A name builds rig ``rig`` with that inner loop as the rig tunes it
        (:func:`innerloop.make_rig`); a ``Rig`` is played as built.
    rig : "realistic" or "ideal", optional
        The rig a controller name builds: default ``plant.imperfections.DEFAULT_RIG``, the
        realistic rig, as every command.
    bus : BusParameters, optional
        The vehicle on the rig a controller name builds (default the shipped bus;
        :func:`plant.vehicles.load_vehicle`); not with a ``Rig`` (it carries its own).  The run
        file's metadata and the result's ``meta`` record the rig's vehicle (``vehicle``,
        :func:`plant.vehicles.vehicle_record`).
    frf : identification.FrequencyResponse, optional
        Drives -> responses (:func:`rpc.io.read_frf`).  None: the rig is identified first, the
        excitation shaped by ``identify_target`` (a target file or :class:`~rpc.targets.Target`).
    method, gain, tol_pct, max_iter, band, channels, weights, limits, taper_s, safety, accept :
        See :class:`IterationSettings` (defaults: classic, gain 0.5, 2 %, 10 drives, 0.5-50 Hz,
        the spindle accelerations, unit weights, :data:`LIMITS`, a 1 s taper, the default
        :class:`PlaySafety`, no acceptance criteria but the rms tolerance).  The improved law does not use ``gain``: its steps are full steps
        on its model (:class:`LawSettings`).
    state_path : str or Path, optional
        HDF5 run file written atomically after every drive; ``resume=True`` continues from it.
    progress : callable, optional
        Gets one line of text per event (stderr in the CLI).
    simulate : callable, optional
        Drive TimeHistory (4, n) -> responses TimeHistory (names include the channels), instead
        of the rig; ``meta['max_current_a']`` is checked if present; ``checks_abort = True`` on it
        says it takes ``abort=`` and has the rig watch the levels.
    half_stroke, rated_current : float, optional
        m and A for the limits: the rig's; required with a custom ``simulate`` and no ``Rig``.

    Returns
    -------
    IterationResult
        Its :class:`IterationStatus`, one :class:`IterationRecord` per drive, the result's drive
        and responses.  A drive that aborts stops the run (ABORTED, :attr:`IterationResult.abort`;
        ``resume`` plays it again).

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
                                         safety=safety, accept=accept)
    engine, simulate, own_rig = _engine_for(target, cfg, controller, rig, simulate, frf, half_stroke,
                                            rated_current, progress, bus)
    if resume:
        why = _resume(engine, state_path)
        if why:
            return engine.result(engine.run.controller)
    else:
        _start(engine, frf, identify_target)
    _play(engine, simulate, own_rig, state_path)
    engine.finish()
    engine.save(state_path, done=True)
    return engine.result(engine.run.controller)


def _engine_for(target, cfg, controller, rig, simulate, frf, half_stroke, rated_current,
                progress, bus=None) -> tuple[IterationEngine, Simulate, bool]:
    """The engine of a simulated run, the rig as a ``simulate`` callable and whether the rig
    checks the abort levels itself (the default simulate, or a wrapper of it that says it
    forwards ``abort=`` to the rig: ``simulate.checks_abort = True``)."""
    rig_obj, controller = _rig_of(controller, rig, simulate, bus)
    own_rig = simulate is None or bool(getattr(simulate, "checks_abort", False))
    if rig_obj is not None:
        half_stroke = rig_obj.actuator.half_stroke if half_stroke is None else half_stroke
        rated_current = rig_obj.actuator.rated_current if rated_current is None else rated_current
    elif half_stroke is None or rated_current is None:
        raise IterationError("with a custom simulate and no Rig, give half_stroke (m) and "
                             "rated_current (A): the limits depend on them")
    engine = IterationEngine.prepare(target, cfg, controller, half_stroke, rated_current, rig_obj,
                                     progress)
    engine.rig = rig_obj
    if rig_obj is not None and getattr(rig_obj, "bus", None) is not None:
        from plant.vehicles import vehicle_record

        engine.vehicle = vehicle_record(rig_obj.bus)
    run = engine.run
    if simulate is None:     # the physical model needs the plates measured: the rig records them
        simulate, _ = rig_simulator(rig_obj, run.chans, plates=engine.nominal is not None)
    engine.settings_record["inputs"] = input_fingerprint(run.target, frf, rig_obj, controller,
                                                         half_stroke, rated_current)
    # the lab's model of its inner loop, for the toolkit's rigs (a custom simulate: none)
    if engine.nominal is not None and rig_obj is not None and own_rig:
        engine.servo = ServoModel.of_rig(rig_obj)
    return engine, simulate, own_rig


def _resume(engine: IterationEngine, state_path) -> str | None:
    """Resume the run saved in ``state_path``; returns why there is nothing left to do (None:
    the run goes on)."""
    if state_path is None or not Path(state_path).exists():
        raise IterationError(f"nothing to resume: {state_path} does not exist")
    st = engine.resume(state_path, check_resume)
    if st.get("aborted"):                 # replay the drive that aborted (levels may differ now)
        engine.replay_abort()
    engine.say(f"resuming after iteration {engine.k_done} from {state_path}")
    why = nothing_to_resume(st, engine.k_done, engine.cfg.max_iter)
    if why:
        engine.message = why
        engine.say(why)
    else:
        engine.message = ""      # the saved run's last message ("not converged after 3 ...") is not this run's
    return why


def _start(engine: IterationEngine, frf, identify_target) -> None:
    """A fresh run on ``frf``, or on the rig identified first (shaped by ``identify_target``)."""
    if frf is None:
        from ..identify import identify_rig

        controller = engine.run.controller
        engine.say(f"identifying the rig ({controller}) ...")
        frf = identify_rig(engine.rig if engine.rig is not None else controller, target=identify_target,
                           excitation="multisine", band=engine.cfg.band, responses=engine.run.chans,
                           seed=0, progress=engine.say).frf
        engine.settings_record["inputs"]["frf_sha256"] = frf_sha256(frf)
    engine.start(frf)


def _rig_of(controller: Any, rig: str | None, simulate: Any, bus: Any = None) -> tuple[Any, str]:
    """The rig a run plays (None with a custom ``simulate`` and a controller name) and the
    controller's name; ``bus`` the vehicle on a rig built by name."""
    from innerloop import Rig, make_rig
    from plant.imperfections import DEFAULT_RIG
    from plant.parameters import ParameterError

    if not isinstance(controller, str):
        if not isinstance(controller, Rig):
            raise IterationError(f"controller must be 'nlc', 'pid' or a Rig, got {type(controller).__name__}")
        if rig is not None or bus is not None:
            raise IterationError("give a controller name with rig= and bus=, or a Rig without them")
        return controller, controller.controller.name
    name = controller.strip().lower()
    if simulate is not None:
        if bus is not None:
            raise IterationError("bus= builds the rig; a custom simulate plays its own")
        return None, name
    if name not in ("nlc", "pid"):
        raise IterationError(f"unknown controller {name!r}; choose nlc or pid")
    try:                   # the inner loop as the rig tunes it, as every command builds it
        return make_rig(name, DEFAULT_RIG if rig is None else rig, bus=bus), name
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
