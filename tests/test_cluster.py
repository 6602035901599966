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


# -- issue 37: interrupts and failures end the cluster quietly ---------------------------------------


def _group_signals() -> list[object]:
    import signal

    return [signal.getsignal(s) for s in (signal.SIGINT, signal.SIGHUP)]


def test_the_workers_ignore_the_terminals_group_signals() -> None:
    """A Ctrl-C or a hang-up reaches every process of the group; the workers leave it to the
    command, which closes the cluster (interkey.cluster.dask_setup, interkey/__main__.py)."""
    import signal

    from interkey.cluster import cluster_client

    with cluster_client(1) as client:
        (handlers,) = client.run(_group_signals).values()
    assert handlers == [signal.SIG_IGN, signal.SIG_IGN]
    assert signal.getsignal(signal.SIGINT) is not signal.SIG_IGN  # this process keeps its own


def _fails(job: int) -> int:
    from interkey.errors import InterkeyError

    if job == 1:
        raise InterkeyError(f"job {job}: bad input")
    return job


def _dies(job: int) -> int:
    import signal

    os.kill(os.getpid(), signal.SIGKILL)
    return job


def test_a_failing_job_is_raised_here_and_the_workers_say_nothing(capfd) -> None:
    """The job's error comes back as itself (the command prints it as one line); the worker's own
    "Compute Failed" record (30 lines on the terminal before) is silenced."""
    import pytest

    from interkey.errors import InterkeyError
    from interkey.evaluation.parallel import map_jobs

    with pytest.raises(InterkeyError, match="job 1: bad input"):
        map_jobs(_fails, [0, 1, 2], workers=2)
    err = capfd.readouterr().err
    assert "Compute Failed" not in err and "Traceback" not in err, err


def test_a_worker_that_dies_is_one_line() -> None:
    import dask
    import pytest

    from interkey.errors import InterkeyError
    from interkey.evaluation.parallel import map_jobs

    with (
        dask.config.set({"distributed.scheduler.allowed-failures": 0}),
        pytest.raises(InterkeyError, match="a worker process died while it ran a task"),
    ):
        map_jobs(_dies, [0, 1], workers=2)
