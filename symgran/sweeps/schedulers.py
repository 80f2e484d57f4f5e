"""Where a sweep's points run: in this process, on a local Dask cluster, or on a running one.

``sync`` evaluates the tasks one after another here (for debugging, and without Dask).
``local`` starts an embedded ``distributed.LocalCluster`` of worker processes, one thread each
(one per core unless ``workers`` says otherwise), and stops it when the sweep ends or is
interrupted.  Any other value is a scheduler's address (``tcp://host:8786``): its workers run the
tasks.  Dask is the field's standard for this (a task graph, worker processes, a scheduler a
cluster can run); it is an optional dependency, ``pip install 'symgran[sweep]'``.
Results come back in the order they finish; the journal sorts them.
"""
from __future__ import annotations

import logging
import os

from .point import evaluate

__all__ = ["DaskMissing", "check", "run_tasks"]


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
        futures = client.map(evaluate, tasks, pure=False)
        for future in distributed.as_completed(futures):
            yield future.result()
    finally:          # a sweep interrupted (SIGINT) stops its cluster and leaves no worker behind
        client.close()
        if cluster is not None:
            cluster.close()
