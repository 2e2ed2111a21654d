"""Checks made before any work: memory a run needs, outputs that are inputs, writable folders.

Every check raises a :class:`plant.errors.InputError` (a :class:`~plant.errors.ToolkitError`)
with one line naming the value, so the ``rpc`` group prints it and exits 1 before a sample is
simulated.

Memory: the rig and the bus on the road are simulated at the control rate (5 kHz) and keep every
state of every sample; measured on ``rpc road``, a simulated second holds about 3 MB
(:data:`BYTES_PER_SIM_SECOND`, about 80 float64 values per 5 kHz sample).  A run whose estimate is
above half of the machine's available memory (:func:`available_memory`, ``/proc/meminfo``
``MemAvailable``; ``$RPC_MEMORY_BYTES`` overrides it) is refused with both numbers.

``rpc road`` (making a target) no longer keeps the 5 kHz record: it simulates in segments and
keeps the target at the file rate (:func:`road_target_bytes`, measured in ``docs/roads.md``:
about 0.4 MB per simulated second above a base of ~330 MB, e.g. ~0.5 GB for a 10-minute road).
``rpc iterate`` plays its drives in segments too and keeps the record at 1024 Hz
(:func:`iteration_bytes`, measured in ``docs/iteration.md``).
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Mapping

from plant.errors import InputError

__all__ = ["SIM_RATE_HZ", "BYTES_PER_SIM_SECOND", "MEMORY_FRACTION", "available_memory",
           "format_bytes", "simulation_bytes", "check_memory", "check_sim_seconds",
           "ROAD_TARGET_BASE_BYTES", "ROAD_TARGET_BYTES_PER_SIM_SECOND", "road_target_bytes",
           "check_road_target_seconds", "ITERATION_BASE_BYTES", "ITERATION_BYTES_PER_SECOND",
           "iteration_bytes", "check_iteration_seconds", "check_target_seconds",
           "refuse_same_file", "check_writable_folder"]

SIM_RATE_HZ = 5000.0                       # the rig's control rate (data/rig.toml [simulation])
BYTES_PER_SIM_SECOND = SIM_RATE_HZ * 80 * 8  # ~80 float64 per sample kept (measured: 2.9 MB/s)
BASE_BYTES = 500e6                         # the process itself: numba, LLVM, numpy (~400 MB)
#: ``rpc road`` in segments (rpc.targets.make_road_target): the process and one 30 s segment,
#: then per simulated second the road profile, the 2048 Hz wheel inputs, the 1024 Hz target and
#: the file written (measured 0.31 GB at 30 s, 0.52 GB at 10 min: docs/roads.md; with margin).
ROAD_TARGET_BASE_BYTES = 350e6
ROAD_TARGET_BYTES_PER_SIM_SECOND = 0.45e6
#: ``rpc iterate`` (the drives played in segments: innerloop.play_drive): the process, the
#: identification and one segment, then per second of target the record at the iteration's
#: 1024 Hz: the target file, the spectra and the per-line 4x4 FRF and inverse on the record's grid
#: (measured 0.85 GB at 10 min, 3.59 GB at 60 min: docs/iteration.md; with margin).
ITERATION_BASE_BYTES = 400e6
ITERATION_BYTES_PER_SECOND = 1.0e6
MEMORY_FRACTION = 0.5                      # refuse above this share of the available memory


def available_memory() -> float | None:
    """Bytes of memory available to a new run: ``$RPC_MEMORY_BYTES``, else the least of the
    machine's (``MemAvailable`` of ``/proc/meminfo``, else free physical pages), the process's
    address-space limit (``ulimit -v``) less what it maps already, and its cgroup's
    ``memory.max`` less ``memory.current`` (a container); None when none is known."""
    env = os.environ.get("RPC_MEMORY_BYTES")
    if env:
        try:
            return float(env)
        except ValueError:
            pass
    found = [v for v in (_machine_available(), _rlimit_available(), _cgroup_available()) if v is not None]
    return min(found) if found else None


def _machine_available() -> float | None:
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return float(line.split()[1]) * 1024.0
    except OSError:
        pass
    try:
        return float(os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):
        return None


def _rlimit_available() -> float | None:
    """``RLIMIT_AS`` (soft) less the process's mapped size (``VmSize``); None without a limit."""
    try:
        import resource

        soft, _ = resource.getrlimit(resource.RLIMIT_AS)
        if soft == resource.RLIM_INFINITY:
            return None
        with open("/proc/self/status") as f:
            vm = next((float(ln.split()[1]) * 1024.0 for ln in f if ln.startswith("VmSize:")), 0.0)
        return max(float(soft) - vm, 0.0)
    except (ImportError, OSError, ValueError):
        return None


def _cgroup_available() -> float | None:
    """This process's cgroup limit less its use (v2 ``memory.max`` - ``memory.current``, v1
    ``memory.limit_in_bytes`` - ``memory.usage_in_bytes``: a container's limit); None when
    unlimited or unknown."""
    try:
        with open("/proc/self/cgroup") as f:
            groups = dict(ln.strip().split(":", 2)[1:] for ln in f if ln.count(":") >= 2)
    except OSError:
        return None
    for key, root, limit_file, use_file in (("", "/sys/fs/cgroup", "memory.max", "memory.current"),
                                            ("memory", "/sys/fs/cgroup/memory",
                                             "memory.limit_in_bytes", "memory.usage_in_bytes")):
        rel = groups.get(key)
        if rel is None:
            continue
        base = os.path.join(root, rel.lstrip("/"))
        try:
            with open(os.path.join(base, limit_file)) as f:
                text = f.read().strip()
            if text == "max" or float(text) >= 2.0 ** 60:     # v1 writes "unlimited" as ~2^63
                continue
            with open(os.path.join(base, use_file)) as f:
                return max(float(text) - float(f.read().strip()), 0.0)
        except (OSError, ValueError):
            continue
    return None


def format_bytes(n: float) -> str:
    """``3.2e9`` -> ``"3.2 GB"`` (decimal units)."""
    for unit, f in (("TB", 1e12), ("GB", 1e9), ("MB", 1e6)):
        if abs(n) >= f:
            return f"{n / f:.3g} {unit}"
    return f"{n / 1e3:.3g} kB"


def simulation_bytes(sim_seconds: float, factor: float = 1.0) -> float:
    """Estimated peak bytes of a run simulating ``sim_seconds`` at 5 kHz (``factor`` copies)."""
    return BASE_BYTES + float(sim_seconds) * BYTES_PER_SIM_SECOND * float(factor)


def check_memory(needed_bytes: float, what: str, hint: str = "") -> None:
    """Refuse ``what`` when ``needed_bytes`` is above :data:`MEMORY_FRACTION` of the available
    memory (nothing is refused when the machine's memory cannot be read)."""
    if needed_bytes != needed_bytes or needed_bytes == float("inf"):
        raise InputError(f"{what}: the size of the run cannot be computed")
    avail = available_memory()
    if avail is None or needed_bytes <= MEMORY_FRACTION * avail:
        return
    tail = f"; {hint}" if hint else ""
    raise InputError(f"{what} needs about {format_bytes(needed_bytes)} of memory, more than half of "
                     f"the {format_bytes(avail)} this machine has available{tail}")


def _finite_seconds(seconds: float, what: str, noun: str = "the simulated time") -> float:
    """``seconds`` as a float, or :class:`InputError` naming ``what`` when it is NaN or infinite."""
    s = float(seconds)
    if not (s == s) or s == float("inf"):
        raise InputError(f"{what}: {noun} {s} s is not finite")
    return s


def check_sim_seconds(sim_seconds: float, what: str, hint: str = "", factor: float = 1.0) -> None:
    """:func:`check_memory` for a run simulating ``sim_seconds`` at the rig's 5 kHz."""
    s = _finite_seconds(sim_seconds, what)
    check_memory(simulation_bytes(s, factor),
                 f"{what} ({s:.6g} s simulated at {SIM_RATE_HZ / 1e3:g} kHz)", hint)


def road_target_bytes(sim_seconds: float) -> float:
    """Estimated peak bytes of ``rpc road`` making a target of ``sim_seconds`` (in segments)."""
    return ROAD_TARGET_BASE_BYTES + float(sim_seconds) * ROAD_TARGET_BYTES_PER_SIM_SECOND


def check_road_target_seconds(sim_seconds: float, what: str, hint: str = "") -> None:
    """:func:`check_memory` for making a road target of ``sim_seconds`` (:func:`road_target_bytes`)."""
    s = _finite_seconds(sim_seconds, what)
    check_memory(road_target_bytes(s), f"{what} ({s:.6g} s simulated in segments)", hint)


def iteration_bytes(seconds: float) -> float:
    """Estimated peak bytes of ``rpc iterate`` on a target of ``seconds`` (drives in segments)."""
    return ITERATION_BASE_BYTES + float(seconds) * ITERATION_BYTES_PER_SECOND


def check_iteration_seconds(seconds: float, what: str, hint: str = "") -> None:
    """:func:`check_memory` for iterating a target of ``seconds`` (:func:`iteration_bytes`)."""
    s = _finite_seconds(seconds, what, "the target's length")
    check_memory(iteration_bytes(s), f"{what} (drives played in segments)", hint)


def check_target_seconds(seconds: float) -> None:
    """:func:`check_iteration_seconds` for a target of ``seconds``: the one refusal of a target
    too long to iterate, made from the file's header before it is read
    (:func:`rpc.targets.read_target`) and on the record itself (``prepare_target``)."""
    s = _finite_seconds(seconds, "a target", "the target's length")
    check_iteration_seconds(s, f"a {s:.6g} s target", "cut the target into shorter sections")


def _same(a: str | os.PathLike, b: str | os.PathLike) -> bool:
    try:
        if os.path.exists(a) and os.path.exists(b):
            return os.path.samefile(a, b)
    except OSError:
        pass
    return os.path.realpath(a) == os.path.realpath(b)


def refuse_same_file(output: str | os.PathLike, inputs: Mapping[str, str | os.PathLike | None]) -> None:
    """Refuse an output that is one of the inputs (same path or the same file by another name),
    even with ``--force``: the input would be replaced by the result."""
    for label, path in inputs.items():
        if path is not None and _same(output, path):
            raise InputError(f"{os.fspath(output)}: the output is the {label} file; write the result "
                             f"to another file (the input would be lost)")


def refuse_inside(folder: str | os.PathLike, inputs: Mapping[str, str | os.PathLike | None]) -> None:
    """Refuse an output folder holding one of the inputs (the folder is replaced at the end)."""
    root = os.path.realpath(folder)
    for label, path in inputs.items():
        if path is not None and os.path.realpath(path).startswith(root + os.sep):
            raise InputError(f"{os.fspath(folder)}: the output folder holds the {label} file "
                             f"{os.fspath(path)}; the folder is replaced at the end: move the "
                             f"{label} out of it or write to another folder")


def check_writable_folder(folder: str | os.PathLike) -> Path:
    """Check, before any work, that files can be created in ``folder`` (created, parents too, if
    missing): one line naming the folder when not.  Returns the folder."""
    p = Path(folder)
    try:
        p.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise InputError(f"{os.fspath(folder)}: exists and is not a folder") from None
    except OSError as exc:
        raise InputError(f"{os.fspath(folder)}: cannot create the folder: {exc.strerror or exc}") from None
    if not p.is_dir():
        raise InputError(f"{os.fspath(folder)}: exists and is not a folder")
    try:
        fd, name = tempfile.mkstemp(prefix=".rpc-write-check.", dir=p)
        os.close(fd)
        os.unlink(name)
    except OSError as exc:
        raise InputError(f"{os.fspath(folder)}: cannot write in this folder: "
                         f"{exc.strerror or exc}") from None
    return p
