"""A local ``dask.distributed`` cluster for the project's CPU-bound jobs (the tiled database build,
the benchmark's jobs): worker processes of one thread, started with an environment that does not
slow numpy-heavy code down.

Two of Dask's defaults cost the stages about half their speed on a worker (measured: a 3x3-town
build on 2 workers, 11-14 s with this cluster against 24-25 s with Dask's defaults, the worker
CPU per tile 1.7x that of the same tile in one process):

* the Nanny sets ``MALLOC_TRIM_THRESHOLD_`` in every worker's environment; setting it switches
  glibc's dynamic mmap threshold off, so every temporary array above 128 KiB (imprints, range
  images) is mapped and unmapped again, and its pages faulted and zeroed each time;
* the worker's statistical profiler samples every thread's stack every 10 ms.

The thread limits of the Nanny's environment (OpenMP, MKL, OpenBLAS: one thread each) are kept.
A cluster given by address (``--scheduler``) has the environment its owner gave it.

Closing a local cluster, a worker whose heartbeat is in flight when the scheduler goes logs
"Failed to communicate with scheduler during heartbeat" and a 30-line traceback
(dask/distributed#7105): nothing is wrong, every result is in, but the user reads a crash at the
end of a 20-minute benchmark. :func:`quiet_close` mutes that one message on the workers of a
cluster the project owns, once its results are in and it is about to close.
"""

from __future__ import annotations

import logging
from typing import Any

WORKER_ENVIRON = {"OMP_NUM_THREADS": 1, "MKL_NUM_THREADS": 1, "OPENBLAS_NUM_THREADS": 1}
"""The environment of every worker process (Dask's default without ``MALLOC_TRIM_THRESHOLD_``)."""


def local_cluster(n_workers: int, **options: Any) -> Any:
    """A ``LocalCluster`` of ``n_workers`` processes of one thread each, with
    :data:`WORKER_ENVIRON` and the profiler off; its dashboard on any free port, its logs at
    warnings. ``options`` go to ``LocalCluster`` (e.g. ``memory_limit``) and override these."""
    import dask
    from dask.distributed import LocalCluster

    kwargs: dict[str, Any] = {
        "n_workers": n_workers,
        "threads_per_worker": 1,
        "processes": True,
        # The HTTP server on any free port: never clash with another cluster on this machine.
        "dashboard_address": ":0",
        "silence_logs": logging.WARNING,
    }
    kwargs.update(options)
    # The Nanny hands the configuration current at its start to its worker process.
    with dask.config.set(
        {
            "distributed.nanny.pre-spawn-environ": dict(WORKER_ENVIRON),
            "distributed.worker.profile.enabled": False,
        }
    ):
        return LocalCluster(**kwargs)


HEARTBEAT_AT_CLOSE = "Failed to communicate with scheduler during heartbeat"
"""The start of the message a worker logs when its heartbeat meets a closed scheduler."""


class ClosingHeartbeat(logging.Filter):
    """Drops the records of :data:`HEARTBEAT_AT_CLOSE`; every other record passes."""

    def filter(self, record: logging.LogRecord) -> bool:
        return not record.getMessage().startswith(HEARTBEAT_AT_CLOSE)


def mute_closing_heartbeat() -> None:
    """Install :class:`ClosingHeartbeat` on this process's ``distributed.worker`` logger (once)."""
    logger = logging.getLogger("distributed.worker")
    if not any(isinstance(f, ClosingHeartbeat) for f in logger.filters):
        logger.addFilter(ClosingHeartbeat())


def quiet_close(client: Any) -> None:
    """Mute :data:`HEARTBEAT_AT_CLOSE` on every worker of ``client``'s cluster; call it only when
    the results are in and the cluster is the project's own (a user's scheduler keeps its logs).
    A worker that fails to run it is left as it is (``on_error="ignore"``: closing anyway)."""
    client.run(mute_closing_heartbeat, on_error="ignore")


__all__ = ["HEARTBEAT_AT_CLOSE", "WORKER_ENVIRON", "ClosingHeartbeat", "local_cluster", "quiet_close"]
