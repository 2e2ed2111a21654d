"""rpc: iterative drive-file generation (time waveform replication) for a four-post rig.

The packages stack one way (docs/architecture.md): :mod:`plant` (physics, signals, roads) <-
:mod:`innerloop` (load-plate controllers, the closed-loop rig) <- :mod:`identification` (FRF
estimators) <- :mod:`rpc` (workflows, files, reports, the ``rpc`` command).  This namespace is
the curated face of the workflows::

    from rpc import read_target, identify_rig, iterate, run_point

    target = read_target("road_response.h5")          # responses + wheel inputs, read once
    ident = identify_rig("nlc", target=target)         # MIMO FRF of the rig (multisine BLA)
    result = iterate(target.responses, controller="nlc", frf=ident.frf)

Names load on first use, so ``import rpc.io`` (file formats only) stays light.
Rooms, bottom up (docs/architecture.md): :mod:`rpc.io` (file formats), :mod:`rpc.targets`,
:mod:`rpc.identify`, :mod:`rpc.iteration` (the drive iteration), :mod:`rpc.lab` (drive files, a
lab's rig through files), :mod:`rpc.campaigns` (the point pipeline, compare, paper, study, the
report in the browser), :mod:`rpc.cli` (the ``rpc`` command).
"""

from __future__ import annotations

import importlib
from typing import Any

__version__ = "0.1.0"

#: public name -> the module it lives in (loaded on first access)
_FACE = {
    "ToolkitError": "plant.errors",
    "TimeHistory": "plant.signals",
    "Rig": "innerloop",
    "FrequencyResponse": "identification",
    "Target": "rpc.targets",
    "read_target": "rpc.targets",
    "make_road_target": "rpc.targets",
    "identify_rig": "rpc.identify",
    "RigIdentification": "rpc.identify",
    "iterate": "rpc.iteration",
    "IterationResult": "rpc.iteration",
    "IterationStatus": "rpc.iteration",
    "IterationError": "rpc.iteration",
    "run_point": "rpc.campaigns.pipeline",
    "PointResult": "rpc.campaigns.pipeline",
    "outer_loop_figures": "rpc.campaigns.pipeline",
    "run_compare": "rpc.campaigns.compare",
    "write_html_report": "rpc.campaigns.html_report",
}

__all__ = ["__version__", *_FACE]


def __getattr__(name: str) -> Any:
    if name in _FACE:
        value = getattr(importlib.import_module(_FACE[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'rpc' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_FACE))
