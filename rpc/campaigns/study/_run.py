"""The study run: every point not yet in the table submitted to a Dask cluster
(:func:`run_study`), each finished row written into the table as it arrives; the result
(:class:`StudyResult`)."""

from __future__ import annotations

import contextlib
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from plant.channels import CORNERS
from plant.errors import one_line

from ..._json import jsonable
from ._point import run_study_point
from ._spec import RESULTS_FILE, Progress, StudyError, StudySpec
from ._table import read_results, write_study_results

__all__ = ["StudyResult", "run_study", "warm_kernels", "check_worker_versions"]


# -- the study --------------------------------------------------------------------------------
@dataclass(frozen=True)
class StudyResult:
    """The rows of the study's grid points (grid order), and what this run did."""

    spec: StudySpec
    rows: list[dict[str, Any]]
    executed: list[str]
    skipped: list[str]
    lost: list[str]
    results_file: str
    wall_time_s: float
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def complete(self) -> bool:
        return not self.lost and len(self.rows) == len(self.spec.points)

    def to_json(self, report: str | None = None) -> dict[str, Any]:
        return jsonable({"study": self.spec.name, "source": self.spec.source, "settings": self.spec.settings,
                        "points": len(self.spec.points), "executed": len(self.executed),
                        "skipped": len(self.skipped), "lost": self.lost, "complete": self.complete,
                        "results_file": self.results_file, "report": report,
                        "wall_time_s": self.wall_time_s, "findings": self.findings(), "rows": self.rows,
                        **self.meta})

    def findings(self) -> list[dict[str, Any]]:
        """The findings the rows allow (:func:`rpc.campaigns.study._findings.findings`)."""
        from ._findings import findings

        return findings(self.rows)


def warm_kernels() -> None:
    """Load (or compile once) every kernel a point uses, in this process, before workers start
    (they then load the on-disk cache instead of compiling it concurrently)."""
    from innerloop import NLC, PID, Rig, make_rig
    from plant.channels import drive_channels
    from plant.on_road import simulate_road
    from plant.parameters import default_actuator

    from plant.signals import TimeHistory

    z = TimeHistory(np.zeros((4, 64)), 1024.0, drive_channels(), ("m",) * 4)
    Rig(NLC.paper_road()).simulate(z)
    Rig(PID.paper_road()).simulate(z)
    Rig(NLC.paper_road(), nlc_model=default_actuator()).simulate(z)
    for name in ("nlc", "pid"):
        make_rig(name, "realistic").simulate(z)
    simulate_road(TimeHistory(np.zeros((4, 256)), 2048.0, tuple(f"road_{c}" for c in CORNERS), ("m",) * 4))


@contextlib.contextmanager
def _sigint_ignored():
    """SIGINT ignored while child processes start (main thread only; otherwise a no-op)."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)


def run_study(spec: StudySpec, out_dir: str | os.PathLike, *, scheduler: str | None = None,
              client: Any = None, n_workers: int | None = None, retries: int = 2, force: bool = False,
              progress: Progress | None = None, on_row: Callable[[dict[str, Any]], None] | None = None
              ) -> StudyResult:
    """Run every grid point of ``spec`` not yet in ``DIR/results.h5``, on Dask.

    Parameters
    ----------
    out_dir : folder of the results table (created).
    scheduler : address of an existing Dask scheduler (``tcp://host:port`` or
        ``tls://host:port``, the client's TLS set in Dask's configuration: docs/study.md); a
        malformed one is refused before anything is made.  Default a local cluster of
        ``n_workers`` (default ``os.cpu_count()``) single-threaded worker processes on
        127.0.0.1, with no HTTP server and TLS with a certificate made for this run
        (:func:`rpc.campaigns.study._cluster.start_local_cluster`), closed at the end.
    client : an existing ``distributed.Client`` (overrides ``scheduler``; left open).
    retries : reruns of a task whose worker died or that raised unexpectedly.
    force : start a new table (the existing rows are discarded); otherwise finished points (their
        key is in the table) are skipped and the table keeps every row it had.
    on_row : called in this process with each new row, after it is written.

    A point whose task is lost (its retries used up) is not written; it is listed in ``lost`` and
    runs again on the next call.
    """
    say = progress or (lambda m: None)
    t0 = time.perf_counter()
    if scheduler is not None and client is None:
        from ._cluster import check_scheduler_address

        scheduler = check_scheduler_address(scheduler)     # before the folder is made
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise StudyError(f"{out}: exists and is not a folder")
    out.mkdir(parents=True, exist_ok=True)
    table = out / RESULTS_FILE
    rows = {} if force else read_results(table)
    todo = [p for p in spec.points if p["key"] not in rows]
    skipped = [p["key"] for p in spec.points if p["key"] in rows]
    if skipped:
        say(f"{len(skipped)} of {len(spec.points)} point(s) already in {table}; skipping them")
    executed: list[str] = []
    lost: list[str] = []
    meta: dict[str, Any] = {}
    if force and table.exists():
        write_study_results(table, rows, spec)
    if todo:
        own_cluster = None
        if client is None:
            from distributed import Client

            if scheduler is None:
                from ._cluster import start_local_cluster

                say("loading the rig kernels ...")
                warm_kernels()
                n = int(n_workers or os.cpu_count() or 1)
                n = max(1, min(n, len(todo)))
                say(f"starting a local Dask cluster of {n} worker process(es) ...")
                # the worker processes leave Ctrl-C to this one (which stops the cluster): they
                # start with SIGINT ignored, so an interrupt prints no traceback per worker.  No
                # HTTP server, TLS with this run's own certificate (rpc.campaigns.study._cluster)
                with _sigint_ignored():
                    own_cluster = start_local_cluster(n)
                client = Client(own_cluster)
            else:
                say(f"connecting to the Dask scheduler at {scheduler} ...")
                try:
                    client = Client(scheduler, timeout="10s")
                except (OSError, TimeoutError) as exc:
                    raise StudyError(f"cannot connect to the Dask scheduler {scheduler}: {exc}") from None
            owns_client = True
        else:
            owns_client = False
        meta["workers"] = len(client.scheduler_info().get("workers", {}))
        meta["scheduler"] = scheduler or ("local cluster" if own_cluster is not None else "given client")
        try:
            meta["toolkit_version"] = check_worker_versions(client)
            executed, lost = _run_on(client, todo, rows, table, spec, retries, say, on_row)
        finally:
            if owns_client:
                client.close()
            if own_cluster is not None:
                own_cluster.close()
    ordered = [rows[p["key"]] for p in spec.points if p["key"] in rows]
    return StudyResult(spec=spec, rows=ordered, executed=executed, skipped=skipped, lost=lost,
                       results_file=str(table), wall_time_s=time.perf_counter() - t0, meta=meta)


def _toolkit_version() -> str:
    from rpc import __version__

    return __version__


def check_worker_versions(client: Any) -> str:
    """Refuse a cluster whose workers run another version of the toolkit than this process (or
    cannot import it): their points would not be this version's numbers.  Returns the version."""
    from rpc import __version__

    try:
        got = client.run(_toolkit_version)
    except Exception as exc:  # noqa: BLE001 - a worker without the toolkit fails to unpickle the call
        raise StudyError(f"the Dask workers cannot run the toolkit ({type(exc).__name__}: {one_line(exc)}); "
                         f"install rpc-toolkit {__version__} on every worker (docs/inner_outer.md)") from None
    bad = {w: v for w, v in got.items() if v != __version__}
    if bad:
        raise StudyError(f"{len(bad)} Dask worker(s) run rpc-toolkit {sorted(set(bad.values()))}, this process "
                         f"{__version__}: install the same version on every worker (docs/inner_outer.md)")
    return __version__


def _run_on(client, todo, rows, table, spec, retries, say, on_row) -> tuple[list[str], list[str]]:
    import uuid

    from distributed import as_completed

    run_id = uuid.uuid4().hex[:8]     # task keys unique per run (a cancelled run may linger)
    futures = {client.submit(run_study_point, p, key=f"rpc-study-{p['key']}-{run_id}", pure=False,
                             retries=int(retries)): p for p in todo}
    say(f"{len(todo)} point(s) submitted ...")
    executed: list[str] = []
    lost: list[str] = []
    done = 0
    try:
        for fut in as_completed(list(futures)):
            p = futures[fut]
            if fut.status != "finished":
                lost.append(p["key"])
                try:
                    err = fut.exception()
                except Exception as exc:  # noqa: BLE001 - cancelled or unreachable
                    err = exc
                say(f"point {p['label']} lost ({type(err).__name__}: {err}); it will run again next time")
                continue
            row = fut.result()
            if row["key"] in rows:      # a duplicate completion: never two rows for one point
                continue
            rows[row["key"]] = row
            write_study_results(table, rows, spec)
            executed.append(row["key"])
            done += 1
            it = row.get("iterations_to_2pct")
            say(f"[{done}/{len(todo)}] {row['label']}: {row['status']}, tracking "
                f"{_fmt(row.get('tracking_error_max_mm'), '.3g')} mm, to 2 % "
                f"{'-' if it is None else it}, floor {_fmt(row.get('floor_pct'), '.2f')} % "
                f"({row['run_time_s']:.1f} s)")
            if on_row is not None:
                on_row(row)
    except BaseException:
        for f in futures:
            f.cancel()
        raise
    return executed, lost


def _fmt(v: Any, spec: str) -> str:
    return "-" if v is None else format(v, spec)
