"""The local Dask cluster's workers run with the environment the stages need (interkey.cluster)."""

from __future__ import annotations

import os

from interkey.cluster import WORKER_ENVIRON, local_cluster


def _worker_state() -> dict[str, object]:
    import dask

    return {
        "trim": os.environ.get("MALLOC_TRIM_THRESHOLD_"),
        "omp": os.environ.get("OMP_NUM_THREADS"),
        "profile": dask.config.get("distributed.worker.profile.enabled"),
        "pid": os.getpid(),
    }


def test_workers_without_malloc_trim_and_profiler() -> None:
    from dask.distributed import Client

    with local_cluster(1) as cluster, Client(cluster) as client:
        (state,) = client.run(_worker_state).values()
    assert state["pid"] != os.getpid()  # a separate worker process
    # glibc's dynamic mmap threshold stays on (Dask's default sets the trim threshold)
    assert state["trim"] is None
    assert state["omp"] == str(WORKER_ENVIRON["OMP_NUM_THREADS"])
    assert state["profile"] is False
