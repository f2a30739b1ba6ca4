"""Running independent jobs on dask: a local cluster by default, a running cluster by address.

Every scene-by-scene or frame-by-frame command (``nyud synth``, ``nyud extract``, ``nyud fill``)
goes through :func:`run_jobs`, so they share one behaviour: ``workers`` single-threaded local
worker processes (one thread in this process when ``workers == 1`` and ``processes`` is false),
or the dask scheduler at ``scheduler`` (``tcp://host:8786``); results come back in job order,
whatever order the workers finish in, so outputs do not depend on the number of workers.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterator, Sequence
from contextlib import ExitStack, contextmanager
from typing import Any

from nyud import progress
from nyud.errors import UserError


def tune_malloc() -> None:
    """Let glibc keep large per-frame arrays on the heap.

    dask's nanny starts workers with ``MALLOC_TRIM_THRESHOLD_`` set, which switches off glibc's
    dynamic mmap threshold: every array above 128 KiB then comes from fresh ``mmap`` pages and
    the page faults cost as much system time as the work itself (seen here: most of a worker's
    time in the kernel). Raising the mmap threshold restores heap reuse. No effect (and no
    error) where glibc is not the allocator.
    """
    import ctypes
    import ctypes.util

    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        libc.mallopt(-3, 64 * 2**20)  # M_MMAP_THRESHOLD
        libc.mallopt(-1, 256 * 2**20)  # M_TRIM_THRESHOLD
    except (OSError, AttributeError):
        pass


def release_free_memory() -> bool:
    """Give the heap's free pages back to the system (glibc ``malloc_trim(0)``).

    :func:`tune_malloc` keeps arrays up to 64 MiB on the heap, so a long job that makes and drops
    many per-frame arrays leaves its worker holding the high-water mark: a chapter-5 fit on 228
    benchmark frames left its worker at 11 GB RSS with ~0.7 GB in use, and two such workers ran
    the machine out of memory. Called after each job (:func:`run_jobs`, ``map_frames``,
    ``nyud reproduce``'s baseline jobs); it costs milliseconds. Returns whether glibc released
    anything; ``False`` (and no error) where glibc is not the allocator.
    """
    import ctypes
    import ctypes.util

    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        return bool(libc.malloc_trim(0))
    except (OSError, AttributeError):
        return False


def call_and_release(fn: Callable, *args) -> Any:
    """``fn(*args)``, then :func:`release_free_memory` (the worker-side wrapper of :func:`run_jobs`)."""
    try:
        return fn(*args)
    finally:
        release_free_memory()


#: comm timeouts of a local cluster (dask's defaults: connect 30 s, tcp 30 s, worker TTL
#: 5 minutes). On a starved machine (a nice-10 ``nyud synth`` at load 15) the local scheduler
#: and its workers missed the 30 s windows and the run died with "scheduler-connection-lost";
#: the same run with these values finished. A value the user set (config file or DASK_*
#: environment variable) is kept.
PATIENT_LOCAL_TIMEOUTS = {"distributed.comm.timeouts.connect": "300s",
                          "distributed.comm.timeouts.tcp": "600s",
                          "distributed.scheduler.worker-ttl": "30 minutes"}


def _patient_local_config() -> dict:
    """:data:`PATIENT_LOCAL_TIMEOUTS` minus the keys the user configured themselves (those whose
    value is not the one dask and distributed ship as their default)."""
    import dask
    import distributed  # noqa: F401  - registers distributed's defaults in dask.config

    shipped = dask.config.merge(*dask.config.defaults)
    return {key: value for key, value in PATIENT_LOCAL_TIMEOUTS.items()
            if dask.config.get(key, None) == dask.config.get(key, None, config=shipped)}


@contextmanager
def dask_client(workers: int = 1, scheduler: str | None = None, *, processes: bool = True) -> Iterator:
    """A dask client: on the running scheduler at ``scheduler``, else on a local cluster (with
    :data:`PATIENT_LOCAL_TIMEOUTS`, so a starved machine slows the run instead of killing it)."""
    import dask
    from dask.distributed import Client, LocalCluster

    if workers < 1 and not scheduler:
        raise UserError("--workers must be at least 1", field="workers", expected=">= 1", got=workers)
    with ExitStack() as stack:
        if scheduler:
            try:
                client = Client(scheduler, timeout="10s")
            except OSError as exc:
                raise UserError(f"cannot reach the dask scheduler ({exc})", field="scheduler",
                                expected="the address of a running dask scheduler", got=scheduler) from None
        else:
            import warnings

            # the nanny hands the parent's dask config to each worker process
            stack.enter_context(dask.config.set(_patient_local_config()))
            with warnings.catch_warnings():
                # with no dashboard the scheduler still binds an HTTP port (8787 first) and warns
                # "Port 8787 is already in use" when another cluster has it: chatter, not a problem
                warnings.filterwarnings("ignore", message="Port .* is already in use", category=UserWarning)
                cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=processes,
                                       dashboard_address=None, silence_logs=logging.ERROR)
            stack.callback(cluster.close)
            client = Client(cluster)
        stack.callback(client.close)   # callbacks run last-in first-out: the client, then the cluster
        client.run(tune_malloc)
        yield client


def _scatter_shared(client, jobs: Sequence[tuple]) -> list[tuple]:
    """``jobs`` with each argument that every job shares (the same object, e.g. a trained model,
    or equal bound methods) sent to the workers once (``scatter``, broadcast) and passed as its
    future: otherwise every task carries its own pickled copy, and a large model times the
    frame count fills the scheduler's and the workers' memory (a frame-parallel predict hung
    under load with its workers gone). Scalars and strings stay inline."""
    import inspect

    jobs = list(jobs)
    if len(jobs) < 2:
        return jobs
    first = jobs[0]
    shared = [i for i, a in enumerate(first)
              if not isinstance(a, (str, bytes, int, float, bool, type(None)))
              and all(len(args) == len(first) and (args[i] is a or (inspect.ismethod(a) and args[i] == a))
                      for args in jobs)]
    if not shared:
        return jobs
    sent = {i: client.scatter(first[i], broadcast=True, hash=False) for i in shared}
    return [tuple(sent.get(i, a) for i, a in enumerate(args)) for args in jobs]


def run_jobs(fn: Callable, jobs: Sequence[tuple], *, workers: int = 1, scheduler: str | None = None,
             processes: bool = True, desc: str = "", key: str = "job",
             on_result: Callable[[int, Any], None] | None = None) -> list[Any]:
    """``[fn(*args) for args in jobs]`` on dask, with a progress bar; results in job order.

    ``on_result(index, result)`` is called as each job finishes (in completion order), so a
    caller can record finished work before the rest is done (a stopped run keeps it)."""
    from dask.distributed import as_completed

    with dask_client(workers, scheduler, processes=processes) as client:
        jobs = _scatter_shared(client, jobs)
        futures = [client.submit(call_and_release, fn, *args, pure=False, key=f"{key}-{i}")
                   for i, args in enumerate(jobs)]
        done = {}
        index = {f.key: i for i, f in enumerate(futures)}
        for future in progress.track(as_completed(futures), total=len(futures), desc=desc):
            done[future.key] = future.result()
            # a gathered result must not stay wanted on its worker: if that worker later dies
            # (out of memory, killed), dask would otherwise run the finished job again
            future.release()
            if on_result is not None:
                on_result(index[future.key], done[future.key])
        return [done[f.key] for f in futures]
