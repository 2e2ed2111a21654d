"""The study's own Dask cluster, closed to other processes (issue 25), and the check of a
``--scheduler`` address.

:func:`start_local_cluster` starts the scheduler and the worker processes on 127.0.0.1 with

* **no HTTP server.**  Dask's scheduler and workers start one even when the dashboard is off
  (``dashboard_address=None`` still listens on 8787: dask/distributed issues 6301, 7207, 8136),
  and its ``/json/identity.json`` gives the scheduler's address to any local process;
  :class:`QuietScheduler` and :class:`QuietWorker` do not start it (their HTTP routes are
  registered, never served).
* **mutual TLS** with a certificate made for this one run (``Security.temporary()``, in memory,
  needs ``cryptography``): every connection to the scheduler, the nannies and the workers must
  present it, so a process without it (a plain ``tcp://`` client, or ``tls://`` with another
  certificate) can neither submit work nor run a function on a worker.

A ``--scheduler`` cluster is the user's own: docs/study.md says what it must set up.
"""

from __future__ import annotations

import logging
from typing import Any

from ._spec import StudyError

__all__ = ["QuietScheduler", "QuietWorker", "start_local_cluster", "check_scheduler_address",
           "SCHEDULER_SCHEMES"]

#: the address schemes ``--scheduler`` accepts (``host:port`` alone means ``tcp://``)
SCHEDULER_SCHEMES = ("tcp", "tls")


class _NoHTTP:
    """A Dask server node that registers its HTTP routes but serves none of them."""

    def start_http_server(self, routes, dashboard_address, default_port=0, ssl_options=None):
        from distributed.http.routing import RoutingApplication

        self.http_application = RoutingApplication(routes)      # stopped at close, never served


def _classes():
    from distributed import Scheduler, Worker

    return Scheduler, Worker


Scheduler, Worker = _classes()


class QuietScheduler(_NoHTTP, Scheduler):
    """A Dask scheduler without an HTTP server (no dashboard, no ``/json`` routes)."""


class QuietWorker(_NoHTTP, Worker):
    """A Dask worker without an HTTP server."""


def start_local_cluster(n_workers: int, *, silence_logs: int = logging.CRITICAL) -> Any:
    """A ``SpecCluster`` of ``n_workers`` single-threaded worker processes (nannies) and a
    scheduler on 127.0.0.1, over TLS with a temporary certificate and with no HTTP server;
    ``cluster.security`` holds the certificate (a ``Client(cluster)`` uses it)."""
    from distributed import Nanny, SpecCluster
    from distributed.security import Security
    from distributed.worker_memory import parse_memory_limit

    try:
        security = Security.temporary()
    except ImportError as exc:      # cryptography is a dependency of the toolkit
        raise StudyError(f"cannot secure the local Dask cluster: {exc}") from None
    n = max(1, int(n_workers))
    common = dict(host="127.0.0.1", protocol="tls://", security=security, interface=None)
    scheduler = {"cls": QuietScheduler,
                 "options": dict(common, port=0, services={}, dashboard=False, dashboard_address=None)}
    worker = {"cls": Nanny,
              "options": dict(common, nthreads=1, worker_class=QuietWorker, services={},
                              dashboard=False, dashboard_address=None, silence_logs=silence_logs,
                              memory_limit=parse_memory_limit("auto", 1, n, logger=None))}
    return SpecCluster(scheduler=scheduler, workers={i: worker for i in range(n)}, worker=worker,
                       security=security, silence_logs=silence_logs)


def check_scheduler_address(address: str) -> str:
    """``address`` if it is a Dask scheduler address this toolkit can use (``tcp://host:port``,
    ``tls://host:port`` or ``host:port``), else :class:`StudyError` in one line; nothing is
    contacted."""
    text = str(address).strip()
    hint = "give tcp://HOST:PORT or tls://HOST:PORT (docs/study.md)"
    scheme, sep, rest = text.partition("://")
    if not sep:
        scheme, rest = "tcp", text
    if scheme.lower() not in SCHEDULER_SCHEMES:
        raise StudyError(f"--scheduler {text!r}: the scheme {scheme!r} is not a Dask scheduler's; {hint}")
    host, colon, port = rest.rpartition(":")
    host = host.strip("[]")
    if not colon or not host or "/" in rest or not port.isdigit() or not 1 <= int(port) <= 65535:
        raise StudyError(f"--scheduler {text!r}: not HOST:PORT with a port in 1-65535; {hint}")
    return f"{scheme.lower()}://{rest}"
