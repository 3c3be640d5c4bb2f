"""The Dask client of the commands that run work in parallel (``campaign``, ``report DIR/``): an
embedded LocalCluster on this machine by default, or an existing scheduler (``--scheduler``)."""

from __future__ import annotations

import logging
import os
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from .errors import InputError

if TYPE_CHECKING:
    from distributed import Client

__all__ = ["ClusterInfo", "dask_client", "parse_scheduler_address"]

#: How long the client waits for an existing scheduler to answer, s.
CONNECT_TIMEOUT_S = 10.0
MAX_WORKERS = 256


@dataclass
class ClusterInfo:
    """Where the work runs: ``"embedded"`` (a LocalCluster this command started and stops) or
    ``"external"`` (a scheduler that was already up), its address and its worker slots."""

    kind: str
    address: str
    workers: int
    threads: int

    def describe(self) -> str:
        """One line for the console."""
        where = ("embedded Dask LocalCluster" if self.kind == "embedded"
                 else f"Dask scheduler {self.address}")
        return (f"{where}: {self.workers} worker{'s' if self.workers != 1 else ''}, "
                f"{self.threads} slot{'s' if self.threads != 1 else ''}")


def parse_scheduler_address(text: str, option: str = "--scheduler") -> str:
    """``tcp://HOST:PORT`` from ``HOST:PORT`` or ``tcp://HOST:PORT`` (InputError otherwise)."""
    address = text.strip()
    if "://" not in address:
        address = f"tcp://{address}"
    scheme, _, rest = address.partition("://")
    host, _, port = rest.rpartition(":")
    if scheme not in ("tcp", "tls") or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise InputError(f"{option} {text!r}: expected HOST:PORT or tcp://HOST:PORT (the address "
                         "'dask scheduler' prints)")
    return address


def _quiet_logs() -> None:
    """Dask's own INFO/WARNING lines (worker starts, event-loop notes) off the console: the
    command says what matters in its own words."""
    import dask

    for name in ("distributed", "distributed.nanny", "distributed.scheduler", "distributed.worker",
                 "distributed.core", "distributed.client", "distributed.deploy", "tornado",
                 "bokeh"):
        logging.getLogger(name).setLevel(logging.ERROR)
    dask.config.set({"distributed.logging.distributed": "error",
                     "distributed.admin.system-monitor.gil.enabled": False})


#: Dask settings of the embedded cluster's workers: their statistical profiler (a thread walking
#: every thread's stack each 10 ms) off, the event loop's tick monitor at 1 s instead of 20 ms and
#: the system monitor at 5 s instead of 0.5 s. Each of them takes the GIL on its own thread; a
#: ``builtin`` run (the vehicle, MAVSDK and the pilot handing the GIL to each other thousands of
#: times a second) ran 8.3 % longer in a default worker than in a plain process, 2.8 % with these
#: (the median of 20 runs each, interleaved, load 1.4). Dask's overhead per ``builtin`` run
#: (BENCHMARKS.md "campaign", load 1.4-1.8): +408 ms (30.3 %) without them, +47 ms (3.1 %) with.
#: For workers of your own: ``DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED=False`` and so on in
#: their environment.
EMBEDDED_WORKER_CONFIG = {"distributed.worker.profile.enabled": False,
                          "distributed.admin.tick.interval": "1000ms",
                          "distributed.admin.system-monitor.interval": "5000ms"}


@contextmanager
def dask_client(scheduler: str | None = None, workers: int = 0,
                resources: dict[str, float] | None = None,
                allowed_failures: int = 0) -> Iterator[tuple[Client, ClusterInfo]]:
    """A connected ``distributed.Client`` and a :class:`ClusterInfo`; everything this started is
    stopped at the end (an existing cluster is left running).

    Parameters
    ----------
    scheduler:
        Address of an existing scheduler (``tcp://HOST:PORT``); None: start a LocalCluster.
    workers:
        Embedded cluster: worker processes (0: one per CPU core), one task at a time each.
    resources:
        Embedded cluster: resources each worker offers (``{"px4": 1}``).
    allowed_failures:
        Embedded cluster: how often the scheduler starts a task again by itself after its worker
        died (the callers count and retry attempts themselves, so 0).

    Raises
    ------
    flatuav.errors.InputError
        The scheduler cannot be reached, or has no worker.
    """
    _quiet_logs()
    from distributed import Client

    if scheduler is not None:
        address = parse_scheduler_address(scheduler)
        try:
            client = Client(address, timeout=CONNECT_TIMEOUT_S, set_as_default=False)
        except (OSError, TimeoutError) as exc:
            raise InputError(f"--scheduler {scheduler}: no Dask scheduler answered within "
                             f"{CONNECT_TIMEOUT_S:g} s ({type(exc).__name__}); start one with "
                             "'dask scheduler' and workers with 'dask worker ADDRESS'") from None
        try:
            info = _info(client, "external", address)
            if info.workers == 0:
                client.wait_for_workers(1, timeout=CONNECT_TIMEOUT_S)
                info = _info(client, "external", address)
            yield client, info
        except TimeoutError:
            raise InputError(f"--scheduler {scheduler}: the scheduler has no worker (start one "
                             f"with 'dask worker {address}')") from None
        finally:
            client.close()
        return
    from distributed import LocalCluster

    n = workers or os.cpu_count() or 1
    if not 1 <= n <= MAX_WORKERS:
        raise InputError(f"--workers {workers}: must be 1..{MAX_WORKERS}")
    import dask

    with dask.config.set(EMBEDDED_WORKER_CONFIG):  # the nannies hand it to their workers
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                               dashboard_address=None, host="127.0.0.1",
                               resources=dict(resources or {}) or None,
                               # the scheduler's HTTP routes (no dashboard) on a free port, not 8787
                               scheduler_kwargs={"allowed_failures": allowed_failures,
                                                 "dashboard": False,
                                                 "dashboard_address": "127.0.0.1:0"},
                               silence_logs=logging.ERROR)
    try:
        client = Client(cluster, set_as_default=False)
        try:
            yield client, _info(client, "embedded", cluster.scheduler_address)
        finally:
            client.close()
    finally:
        cluster.close()


def _info(client: Any, kind: str, address: str) -> ClusterInfo:
    workers = client.scheduler_info(n_workers=-1)["workers"]
    threads = sum(int(w.get("nthreads", 1)) for w in workers.values())
    return ClusterInfo(kind, address, len(workers), threads)


def worker_resources(client: Any) -> dict[str, dict[str, float]]:
    """Each worker's declared resources (``dask worker --resources``), by address."""
    workers = client.scheduler_info(n_workers=-1)["workers"]
    return {address: dict(w.get("resources") or {}) for address, w in workers.items()}


def submit_with_bytes(client: Any, function: Any, data: bytes, *args: Any, **kwargs: Any) -> Any:
    """``client.submit(function, data, *args, **kwargs)`` with ``data`` (a log's bytes, up to
    hundreds of MB) scattered to the cluster first instead of embedded in the task graph.

    Embedded, a log over 10 MB made Dask warn "Sending large graph of size 13.91 MiB" on stderr in
    the middle of the command's own output, and made the scheduler hold every log of a folder.
    Scattered (``hash=False``: the bytes are not tokenized), the scheduler holds only a key and
    the data travels once, to the worker that runs the task (no shared file system needed).
    """
    (data_future,) = client.scatter([data], hash=False)
    return client.submit(function, data_future, *args, **kwargs)
