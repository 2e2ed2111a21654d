"""Parameter studies of the inner loop against the outer loop (``rpc study``, issue 7).

A study file (TOML, :func:`load_study`) lists a grid: inner controllers and their gains, vehicle
variants (body mass, damping), roads (IRI, seed, length), speeds and model mismatch (valve spool
dynamics, parameter errors in the NLC's model).  Every grid point is an independent task
(:func:`run_study_point`): make the road target with that vehicle, play the road's wheel inputs on the
rig to measure the inner loop's tracking error (Euclidean load-plate error per actuator, as
:meth:`innerloop.RigResult.tracking_error` and the paper's Table 1), identify the rig
and iterate it (:func:`rpc.campaigns.pipeline.run_point`, the pipeline ``rpc compare`` runs too: multisine
BLA, its nonlinear distortion level, then the drive iteration) and take the outer loop's figures
from the same place (:func:`rpc.campaigns.pipeline.outer_loop_figures`: iterations to 5 % and 2 %,
contraction, error floor, the returned drive's error).

:func:`run_study` runs the points on a Dask cluster (``dask.distributed``; a local cluster on
this machine's cores by default, or an existing scheduler) and streams each finished point into
one results table (``DIR/results.h5``, rewritten atomically after every point), keyed by a hash
of the point's parameters; a restarted study skips the points already in the table.
:mod:`rpc.campaigns.study._report` draws the figures and writes ``report.md``.  See docs/study.md.

The room's modules: ``_spec`` (the study file read, its grid expanded), ``_point`` (one grid
point: its rig and its run), ``_table`` (the results table), ``_run`` (the points on Dask, the
:class:`StudyResult`), ``_report``, ``_findings`` (statements computed from the rows) and
``_levels`` (the realistic rig's imperfection levels).
"""

from ._point import QUALITY_COLUMNS, build_rig, run_study_point
from ._run import StudyResult, check_worker_versions, run_study, warm_kernels
from ._spec import RESULTS_FILE, RESULTS_KIND, StudyError, StudySpec, load_study, parse_study, point_key, point_label
from ._table import read_results, write_study_results

__all__ = ["StudyError", "StudySpec", "StudyResult", "load_study", "parse_study", "run_study_point", "run_study",
           "read_results", "write_study_results", "point_key", "point_label", "build_rig", "warm_kernels",
           "check_worker_versions", "QUALITY_COLUMNS", "RESULTS_FILE", "RESULTS_KIND"]
