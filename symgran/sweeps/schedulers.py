"""Where a sweep's points run: in this process, on a local Dask cluster, or on a running one.

``sync`` evaluates the tasks one after another here (for debugging, and without Dask).
``local`` starts an embedded ``distributed.LocalCluster`` of worker processes, one thread each
(one per core unless ``workers`` says otherwise), and stops it when the sweep ends or is
interrupted.  Any other value is a scheduler's address (``tcp://host:8786``): its workers run the
tasks.  Dask is the field's standard for this (a task graph, worker processes, a scheduler a
cluster can run); it is an optional dependency, ``pip install 'symgran[sweep]'``.
Results come back in the order they finish; the journal sorts them.

On Dask the points go in chunks, ``CHUNKS_PER_WORKER`` per worker: a task costs the scheduler about
1.6 ms, which on a 2-core machine is a tenth of a Fig. 4 path and runs on the cores the workers
need (bench/vs_jax.py measures the sweep).  A chunk's results come back together; an interrupted
sweep loses at most the chunks in flight, which ``--resume`` runs again.
"""
from __future__ import annotations

import logging
import os

from .point import evaluate, evaluate_all

__all__ = ["DaskMissing", "check", "run_tasks"]

CHUNKS_PER_WORKER = 16


class DaskMissing(RuntimeError):
    """The scheduler needs dask.distributed, which is not installed."""


def _distributed():
    try:
        import distributed
    except ImportError as exc:
        raise DaskMissing("a sweep on Dask needs dask.distributed: pip install 'symgran[sweep]' (or run it with "
                          "--scheduler sync)") from exc
    return distributed


def check(scheduler):
    """Raise DaskMissing now, before anything is written, if the scheduler needs Dask and it is absent."""
    if scheduler != "sync":
        _distributed()


def run_tasks(tasks, scheduler="local", workers=None):
    """Yield each task's Result as it finishes."""
    if scheduler == "sync":
        for task in tasks:
            yield evaluate(task)
        return
    if not tasks:
        return
    distributed = _distributed()
    if scheduler == "local":
        n = workers or os.cpu_count() or 1
        cluster = distributed.LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                           dashboard_address=None, silence_logs=logging.ERROR)
        client = distributed.Client(cluster)
    else:
        cluster, client = None, distributed.Client(scheduler)
    try:
        n_workers = max(1, sum(client.nthreads().values()))
        size = max(1, -(-len(tasks) // (n_workers * CHUNKS_PER_WORKER)))
        chunks = [tasks[i:i + size] for i in range(0, len(tasks), size)]
        futures = client.map(evaluate_all, chunks, pure=False)
        for future in distributed.as_completed(futures):
            yield from future.result()
    finally:          # a sweep interrupted (SIGINT) stops its cluster and leaves no worker behind
        client.close()
        if cluster is not None:
            cluster.close()
