"""Independent tasks shared between forked worker processes, results in task order.

``run_shared(tasks, run, jobs, cost)`` splits ``tasks`` between ``jobs``
processes so that each holds about the same total ``cost`` (longest first,
each to the least loaded process).  The calling process runs the first share
itself and forks one child per other share, after everything already loaded:
a child inherits the imported modules and the loaded compiled library instead
of loading them again.  ``run(task)`` must return something JSON can carry;
each child sends its results back through a pipe.

Where a task raises in a child, the parent raises ``WorkerError`` naming the
task, with the child's traceback, once every process is done (so the results
of the others are not lost: they are on ``WorkerError.results``).  A child
that dies without reporting (a signal, a crash in compiled code) is named the
same way, with how it died.  An interrupt of the calling process (SIGINT) or any error there ends
every worker before it propagates: none outlives the command.

Fork is used on Linux only.  On macOS a forked child of a process that has
loaded system frameworks may crash (Python's multiprocessing defaults to
spawn there for that reason) and Windows has no fork: elsewhere the tasks run
one after another in this process, as with ``jobs = 1``.
"""
from __future__ import annotations

import json
import os
import signal
import sys
import traceback
from typing import Callable, Mapping, Sequence

__all__ = ["WorkerError", "available_cores", "fork_is_safe", "run_shared", "split"]


class WorkerError(RuntimeError):
    """A task failed in a worker process; ``results`` holds what every task returned (None where it failed)."""

    def __init__(self, message, results):
        super().__init__(message)
        self.results = results


def available_cores() -> int:
    """The cores this process may run on (its affinity mask where the system has one)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:       # not on Linux
        return os.cpu_count() or 1


def fork_is_safe() -> bool:
    return sys.platform.startswith("linux") and hasattr(os, "fork")


def split(tasks: Sequence[str], jobs: int, cost: Mapping[str, float]) -> list[list[str]]:
    """Shares of ``tasks`` for ``jobs`` processes: longest first, each to the least loaded share.

    Shares keep the tasks' order and empty shares are dropped.  A task missing from
    ``cost`` counts as the most expensive one known, so that an unmeasured task is not
    piled onto a loaded share.
    """
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise ValueError(f"jobs = {jobs!r}: must be an integer >= 1")
    unknown = max(cost.values(), default=1.0)
    weight = {t: float(cost.get(t, unknown)) for t in tasks}
    shares: list[list[str]] = [[] for _ in range(min(jobs, len(tasks)) or 1)]
    load = [0.0] * len(shares)
    for t in sorted(tasks, key=lambda t: -weight[t]):      # sorted is stable: ties keep task order
        k = min(range(len(shares)), key=lambda k: load[k])
        shares[k].append(t)
        load[k] += weight[t]
    order = {t: i for i, t in enumerate(tasks)}
    return [sorted(s, key=order.__getitem__) for s in shares if s]


def run_shared(tasks: Sequence[str], run: Callable[[str], object], jobs: int,
               cost: Mapping[str, float]) -> list:
    """``[run(t) for t in tasks]``, computed by up to ``jobs`` processes (module docstring)."""
    tasks = list(tasks)
    if len(set(tasks)) != len(tasks):
        raise ValueError(f"tasks {tasks}: each task may appear once")
    shares = split(tasks, jobs, cost)
    if len(shares) == 1 or not fork_is_safe():
        return [run(t) for t in tasks]
    sys.stdout.flush()
    sys.stderr.flush()
    children = []                          # (pid, read end, share)
    for share in shares[1:]:
        r, w = os.pipe()
        pid = os.fork()
        if pid == 0:                       # the child: run its share, report, leave without cleanup
            os.close(r)
            _child(share, run, w)
        os.close(w)
        children.append((pid, r, share))
    try:
        return _collect(tasks, shares[0], run, children)
    except BaseException:                  # an interrupt (SIGINT) or an error here: no worker outlives it
        for pid, r, _ in children:
            if pid is not None:
                os.kill(pid, signal.SIGTERM)
        for pid, r, _ in children:
            if pid is not None:
                os.waitpid(pid, 0)
            if r >= 0:
                os.close(r)
        raise


def _collect(tasks, own_share, run, children):
    """Run this process's share, then read every child's report."""
    results: dict[str, object] = {}
    errors: dict[str, str] = {}
    for t in own_share:
        try:
            results[t] = run(t)
        except Exception:
            errors[t] = traceback.format_exc()
    for k, (pid, r, share) in enumerate(children):
        with os.fdopen(r, "rb") as fh:
            data = fh.read()
        children[k] = (pid, -1, share)     # read and closed
        _, status = os.waitpid(pid, 0)
        children[k] = (None, -1, share)    # reaped: its pid may be another process's now
        reported = json.loads(data) if data else {}
        for t in share:
            if t in reported.get("results", {}):
                results[t] = reported["results"][t]
            elif t in reported.get("errors", {}):
                errors[t] = reported["errors"][t]
            else:
                errors[t] = f"its worker process (pid {pid}) ended without a report: {_how_it_ended(status)}"
    ordered = [results.get(t) for t in tasks]
    if errors:
        first = next(t for t in tasks if t in errors)
        raise WorkerError(f"task {first} failed in a worker process:\n{errors[first]}", ordered)
    return ordered


def _child(share, run, w):
    code = 0
    try:
        results, errors = {}, {}
        for t in share:
            try:
                results[t] = run(t)
            except Exception:
                errors[t] = traceback.format_exc()
        payload = json.dumps({"results": results, "errors": errors}).encode()
        with os.fdopen(w, "wb") as fh:
            fh.write(payload)
    except BaseException:                  # a result JSON cannot carry, or an interrupt: no report
        traceback.print_exc()
        code = 1
    finally:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)


def _how_it_ended(status) -> str:
    if os.WIFSIGNALED(status):
        return f"killed by signal {os.WTERMSIG(status)}"
    return f"exit code {os.WEXITSTATUS(status)}"
