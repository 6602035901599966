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


__all__ = ["WORKER_ENVIRON", "local_cluster"]
