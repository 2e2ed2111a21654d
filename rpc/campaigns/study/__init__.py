"""``rpc study``: a grid of points (a TOML spec) run on Dask, one row each, resumable.

:mod:`._spec` reads the study file and expands its grid; the points run and the table is kept
there too; :mod:`._report` writes the report, :mod:`._findings` the statements computed from the
rows, :mod:`._levels` the realistic rig's imperfection levels.  See docs/study.md.
"""

from ._spec import (RESULTS_FILE, RESULTS_KIND, StudyError, StudyResult, StudySpec, build_rig,
                    check_worker_versions, load_study, parse_study, point_key, read_results, run_point,
                    run_study, warm_kernels, write_results)

__all__ = ["StudyError", "StudySpec", "StudyResult", "load_study", "parse_study", "run_point", "run_study",
           "read_results", "write_results", "point_key", "build_rig", "warm_kernels", "check_worker_versions",
           "RESULTS_FILE", "RESULTS_KIND"]
