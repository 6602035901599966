"""The local Dask cluster's workers run with the environment the stages need, and close without
the heartbeat traceback of dask/distributed#7105 (interkey.cluster)."""

from __future__ import annotations

import logging
import os

from interkey.cluster import HEARTBEAT_AT_CLOSE, WORKER_ENVIRON, ClosingHeartbeat, local_cluster, quiet_close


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


def _record(message: str) -> logging.LogRecord:
    return logging.LogRecord("distributed.worker", logging.ERROR, __file__, 1, message, None, None)


def test_the_closing_heartbeat_filter_drops_only_that_message() -> None:
    f = ClosingHeartbeat()
    assert not f.filter(_record(HEARTBEAT_AT_CLOSE + "."))
    assert f.filter(_record("Compute Failed"))
    assert f.filter(_record("Worker heartbeat took %s s"))


def _muted() -> int:
    return sum(isinstance(f, ClosingHeartbeat) for f in logging.getLogger("distributed.worker").filters)


def test_quiet_close_mutes_the_heartbeat_on_every_worker_once() -> None:
    from dask.distributed import Client

    with local_cluster(2) as cluster, Client(cluster) as client:
        assert set(client.run(_muted).values()) == {0}
        quiet_close(client)
        quiet_close(client)
        assert set(client.run(_muted).values()) == {1}
    assert _muted() == 0  # this process's own logger is left alone
