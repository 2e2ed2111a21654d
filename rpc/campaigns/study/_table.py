"""The study's results table (``DIR/results.h5``): every row, rewritten atomically after each
point, read back to resume."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from plant.channels import CORNERS
from plant.errors import one_line

from ._point import QUALITY_COLUMNS
from ._spec import RESULTS_KIND, RESULTS_VERSION, StudyError, StudySpec

__all__ = ["read_results", "write_study_results"]


# -- the results table ----------------------------------------------------------------------
_COLUMNS = ("tracking_error_max_mm", "distortion_db_max", "iterations_to_5pct", "iterations_to_2pct",
            "contraction", "floor_pct", "final_error_pct", "run_time_s", "first_error_pct", *QUALITY_COLUMNS,
            "drive_vs_road_pct", "drive_vs_road_inner_pct")


def read_results(path: str | os.PathLike) -> dict[str, dict[str, Any]]:
    """Rows of a results table, by key (empty if the file does not exist).  A file that is not a
    study results table raises :class:`StudyError`."""
    from ...io import read_run

    p = Path(path)
    if not p.exists():
        return {}
    try:
        run = read_run(p)
    except (ValueError, OSError) as exc:
        raise StudyError(f"{p}: cannot read the results table: {one_line(exc)}") from None
    if run.meta.get("kind") != RESULTS_KIND:
        raise StudyError(f"{p}: not a study results table (kind {run.meta.get('kind')!r})")
    return {r["key"]: r for r in run.meta.get("rows", [])}


def write_study_results(path: str | os.PathLike, rows: dict[str, dict[str, Any]], spec: StudySpec) -> Path:
    """The whole table, written atomically (HDF5 schema v1 ``iteration_run`` content: the rows as
    JSON in the metadata, the main figures as numeric columns in grid order of the rows)."""
    from ...io import write_run

    ordered = list(rows.values())
    arrays = {c: np.array([np.nan if r.get(c) is None else float(r[c]) for r in ordered], float)
              for c in _COLUMNS}
    arrays["tracking_error_mm"] = np.array(
        [[np.nan if not r.get("tracking_error_mm") else r["tracking_error_mm"][c] for c in CORNERS]
         for r in ordered], float).reshape(len(ordered), 4)
    meta = {"kind": RESULTS_KIND, "version": RESULTS_VERSION, "study": spec.name, "source": spec.source,
            "columns": list(_COLUMNS), "row_order": [r["key"] for r in ordered], "rows": ordered}
    return write_run(path, arrays=arrays, meta=meta, force=True)
