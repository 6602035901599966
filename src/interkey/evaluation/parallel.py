"""Independent evaluation jobs (a sequence under one seed, a calibration drive) in this process or
on a local ``dask.distributed`` cluster.

Each job simulates its own drive and is independent of the others, so jobs run on worker
processes (one thread each: the stages are single-threaded numpy / numba / OpenCV), and the
maps and databases they share are sent to every worker once. ``workers <= 1`` runs them one
after the other in this process, without importing Dask.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, TypeVar

from ..progress import ProgressFn

J = TypeVar("J")
R = TypeVar("R")


def map_jobs(
    fn: Callable[..., R],
    jobs: Sequence[J],
    *,
    workers: int = 1,
    shared: dict[str, Any] | None = None,
    progress: ProgressFn | None = None,
    on_result: Callable[[J, R], None] | None = None,
) -> list[R]:
    """``[fn(job, **shared) for job in jobs]``, in job order.

    With ``workers > 1`` the jobs run on a local cluster of that many worker processes (at most
    one per job); ``shared`` (e.g. the map bundles) is scattered to every worker once. ``fn``
    must be importable by the workers (a module-level function). ``progress(done, total)`` is
    called as jobs finish, in any order, and so is ``on_result(job, result)`` in this process
    (e.g. to keep each finished job on disk). An exception in a job is raised here."""
    shared = shared or {}
    if workers <= 1 or len(jobs) <= 1:
        out = []
        for done, job in enumerate(jobs, start=1):
            out.append(fn(job, **shared))
            if on_result is not None:
                on_result(job, out[-1])
            if progress is not None:
                progress(done, len(jobs))
        return out
    from dask.distributed import as_completed

    from ..cluster import cluster_client

    # memory_limit 0: the operating system's limit, not a guess per worker
    with cluster_client(min(workers, len(jobs)), memory_limit=0) as client:
        # One opaque object: Dask looks into dicts, lists and dataclasses it is given (a
        # scattered dict becomes a dict of futures), so the shared values travel wrapped.
        [held] = client.scatter([_Shared(shared)], broadcast=True)
        futures = [client.submit(_call, fn, job, held, pure=False) for job in jobs]
        index = {f.key: i for i, f in enumerate(futures)}
        results: list[Any] = [None] * len(jobs)
        for done, fut in enumerate(as_completed(futures), start=1):
            i = index[fut.key]
            results[i] = fut.result()
            if on_result is not None:
                on_result(jobs[i], results[i])
            if progress is not None:
                progress(done, len(jobs))
        return results


class _Shared:
    """The keyword arguments every job gets, as one object (see :func:`map_jobs`)."""

    def __init__(self, values: dict[str, Any]) -> None:
        self.values = values


def _call(fn: Callable[..., R], job: Any, shared: _Shared) -> R:
    return fn(job, **shared.values)


__all__ = ["map_jobs"]
