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

Interrupts and failures (:func:`cluster_client`, ``docs/reliability.md``): the workers of the
project's own cluster ignore SIGINT and SIGHUP (a Ctrl-C or a hang-up reaches the whole process
group; the command's own process handles it and closes the cluster, which ends the workers), and
their logs are silenced below CRITICAL: every failure of a task is raised in the command's process
(a bug with the worker's traceback), so the workers' "Compute Failed" records would only repeat
it in 30 lines. A worker that dies (killed, out of memory) is one
:class:`~interkey.errors.InterkeyError` line; a scheduler that cannot be reached too.
"""

from __future__ import annotations

import logging
import signal
import socket
import threading
from collections.abc import Iterator
from contextlib import contextmanager, suppress
from typing import Any

from .allocator import keep_freed_memory
from .errors import InterkeyError, clip
from .signals import signals_held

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
        # Every failure is raised in this process (module docstring).
        "silence_logs": logging.CRITICAL,
    }
    kwargs.update(options)
    # The Nanny hands the configuration current at its start to its worker process; the preload
    # makes the workers ignore the group's signals (module docstring).
    with dask.config.set(
        {
            "distributed.nanny.pre-spawn-environ": dict(WORKER_ENVIRON),
            "distributed.worker.profile.enabled": False,
            "distributed.worker.preload": [__name__],
        }
    ):
        return LocalCluster(**kwargs)


GROUP_SIGNALS = tuple(getattr(signal, name) for name in ("SIGINT", "SIGHUP") if hasattr(signal, name))
"""The signals a terminal sends to the whole process group, which the workers ignore."""


def dask_setup(worker: Any) -> None:
    """The workers' preload (``distributed.worker.preload``): ignore :data:`GROUP_SIGNALS` in a
    worker process (where it runs in the main thread). A worker of the ``interkey`` command
    ignores them from its first import already (``interkey/__main__.py``); this covers a cluster
    started from a user's own program, once the worker has started. It also keeps freed memory
    in the worker's heap (:func:`interkey.allocator.keep_freed_memory`)."""
    keep_freed_memory()
    if threading.current_thread() is threading.main_thread():
        for s in GROUP_SIGNALS:
            signal.signal(s, signal.SIG_IGN)


CONNECT_TIMEOUT_S = 10.0
"""How long a scheduler given by address may take to answer, seconds."""


@contextmanager
def cluster_client(workers: int, *, scheduler: str | None = None, **options: Any) -> Iterator[Any]:
    """A ``dask.distributed`` client of the project's own cluster of ``workers`` processes
    (:func:`local_cluster`, ``options`` passed on), or of the cluster at ``scheduler``; closed on
    every way out (results in, an exception, Ctrl-C, SIGTERM), quietly (:func:`quiet_close`) where
    the cluster is ours. A worker that died running a task (``KilledWorker``) and a scheduler that
    cannot be reached are :class:`InterkeyError` lines."""
    from dask.distributed import Client
    from distributed.scheduler import KilledWorker

    cluster = None
    if scheduler is not None:
        _check_reachable(scheduler)
    try:
        if scheduler is None:
            # An interrupt while the cluster starts is held back until it stands (and delivered
            # when the block ends, with ``cluster`` set): a half-started LocalCluster cannot be
            # closed (its close at exit fails with a traceback), a whole one is closed below.
            with signals_held():
                _tracker_ignores_hangup()
                cluster = local_cluster(workers, **options)
        try:
            client = Client(cluster if cluster is not None else scheduler, timeout=CONNECT_TIMEOUT_S)
        except (OSError, TimeoutError) as exc:
            raise InterkeyError(f"--scheduler {scheduler}: cannot connect ({clip(str(exc))})") from None
        try:
            yield client
        except KilledWorker as exc:
            raise InterkeyError(
                "a worker process died while it ran a task (killed, or out of memory?): "
                f"{clip(str(exc), 200)}"
            ) from None
        finally:
            if cluster is not None:
                with suppress(Exception):  # closing anyway; the workers may be gone
                    quiet_close(client)
            client.close()
    finally:
        if cluster is not None:
            cluster.close()


def _tracker_ignores_hangup() -> None:
    """Start multiprocessing's resource tracker (the process the workers' semaphores are
    registered with) with SIGHUP ignored, which it inherits: it ignores SIGINT and SIGTERM
    itself, not SIGHUP, and a hang-up of the process group would kill it, after which its
    successor prints a traceback for every semaphore it never heard of. (A hang-up within the few
    milliseconds of the tracker's start is ignored.)"""
    from multiprocessing import resource_tracker

    hup = getattr(signal, "SIGHUP", None)
    if hup is None or threading.current_thread() is not threading.main_thread():
        resource_tracker.ensure_running()
        return
    held = signal.signal(hup, signal.SIG_IGN)
    try:
        resource_tracker.ensure_running()
    finally:
        signal.signal(hup, held)


def _check_reachable(address: str) -> None:
    """Refuse a ``tcp://host:port`` scheduler that does not accept a connection within
    :data:`CONNECT_TIMEOUT_S` (Dask's own failure leaves a client whose clean-up prints a
    traceback when it is collected); other schemes are left to Dask."""
    scheme, _, rest = address.partition("://")
    if scheme != "tcp":
        return
    host, _, port = rest.rstrip("/").rpartition(":")
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=CONNECT_TIMEOUT_S).close()
    except (OSError, ValueError) as exc:
        raise InterkeyError(f"--scheduler {address}: cannot connect ({clip(str(exc))})") from None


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


__all__ = [
    "HEARTBEAT_AT_CLOSE",
    "WORKER_ENVIRON",
    "ClosingHeartbeat",
    "cluster_client",
    "dask_setup",
    "local_cluster",
    "quiet_close",
]
