"""The Dask cluster a study runs on: an existing scheduler, or a local cluster we start.

``QFTLAB_DASK_SCHEDULER=tcp://host:8786`` (or ``scheduler=``) connects to an existing cluster;
otherwise a ``LocalCluster`` of worker *processes* (one thread each: the kernel holds the GIL
for a whole run), as many as CPU cores unless ``workers`` says otherwise.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

__all__ = ["Cluster", "connect", "SCHEDULER_ENV"]

SCHEDULER_ENV = "QFTLAB_DASK_SCHEDULER"


@dataclass
class Cluster:
    """A connected Dask client and, for a local cluster, the cluster we own."""

    client: object
    local: object | None
    address: str
    priority: str | None = None   # of the workers' processes (rt_engine.studies.tasks.lower_priority)

    def n_workers(self) -> int:
        return len(self.client.scheduler_info(n_workers=-1)["workers"])

    def close(self) -> None:
        try:
            self.client.close()
        finally:
            if self.local is not None:
                self.local.close()


def connect(scheduler: str | None = None, workers: int | None = None, timeout_s: float = 30.0,
            priority: str | None = None) -> Cluster:
    """Connect to ``scheduler`` (or ``$QFTLAB_DASK_SCHEDULER``), else start a local cluster.

    Parameters
    ----------
    scheduler : str, optional
        ``tcp://host:port`` of a running ``dask scheduler``.
    workers : int, optional
        Local cluster size (default: the CPUs this process may use). Ignored with a scheduler.
    timeout_s : float
        How long to wait for the scheduler (and, locally, for the workers).
    priority : str, optional
        ``idle`` / ``nice``: every worker process lowers its priority before its first case
        (`rt_engine.studies.tasks.lower_priority`; the study runner's default, beside the paced
        engine). None: unchanged.
    """
    import dask
    from distributed import Client, LocalCluster

    dask.config.set({"distributed.worker.daemon": False,          # workers may start processes
                     "distributed.scheduler.allowed-failures": 5,  # a task survives 5 dead workers
                     "distributed.admin.tick.limit": "60s"})       # a loaded box stalls; don't warn
    address = scheduler or os.environ.get(SCHEDULER_ENV) or None
    if address:
        client = Client(address, timeout=timeout_s)
        return Cluster(client, None, address, priority)
    n = workers or len(os.sched_getaffinity(0))
    local = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None,
                         host="127.0.0.1", silence_logs=40)
    client = Client(local, timeout=timeout_s)
    client.wait_for_workers(n, timeout=timeout_s)
    return Cluster(client, local, local.scheduler_address, priority)
