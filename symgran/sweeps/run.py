"""Run a sweep: check it against its model, hand its points to a scheduler, journal the results."""
from __future__ import annotations

import dataclasses
import sys
from contextlib import closing
from dataclasses import dataclass

from .journal import Journal
from .point import Task
from .schedulers import check, run_tasks
from .spec import Sweep, SweepSpecError

__all__ = ["SweepSummary", "run_sweep"]


@dataclass(frozen=True)
class SweepSummary:
    points: int
    ran: int                    # this time (the rest were in the journal already)
    failed: int                 # of all points
    csv: object
    sobol: object = None        # sobol.json, for a Sobol' design whose every point succeeded
    note: str = ""              # why a Sobol' design has no indices


def _tasks(sweep: Sweep, todo):
    text = sweep.path_file.read_text(encoding="utf-8")
    points = sweep.points()
    # messages name the path as the sweep file does, so that rows do not depend on where it lies
    return [Task(k, text, sweep.path_name, sweep.engine, tuple(points[k].items()), sweep.reports)
            for k in sorted(todo)]


def run_sweep(sweep: Sweep, out, scheduler="local", workers=None, resume=False, stream=None,
              plots=True) -> SweepSummary:
    """Run every point of ``sweep`` not yet in ``out/sweep.csv`` (all of them unless ``resume``).

    Bad input (a path that cannot be read, a varied name that is not the model's parameter, a
    reported column the trajectory lacks) raises an ``InvalidInputError`` before any point runs."""
    from ..drivers.strain_path import csv_columns
    from ..paths import read_path
    from ..runtime.model import Model
    from ..runtime.validate import InvalidInputError
    path = read_path(sweep.path_file)
    model = Model(path.model)
    extra = ("u", "udot") if path.block is not None else ()
    sweep.check(model.parameter_names, [*csv_columns(model), *extra])
    for name, values in zip(sweep.names, sweep.axes):        # each value in its parameter's range
        for value in values:
            try:
                model.parameters({name: value})
            except InvalidInputError as exc:
                raise SweepSpecError(f"{sweep.at('vary', name)}: vary.{name} = {value!r}: {exc}") from exc
    check(scheduler)
    points = sweep.points()
    journal = Journal(out / "sweep.csv", sweep.names, [r.name for r in sweep.reports])
    try:
        done = journal.resume(points) if resume else journal.start()
    except ValueError as exc:
        raise SweepSpecError(str(exc)) from exc
    todo = [k for k in range(len(points)) if k not in done]
    stream = sys.stderr if stream is None else stream
    shown = getattr(stream, "isatty", lambda: False)()
    try:
        # closing: an interrupt stops the scheduler's cluster here, not when the generator is collected
        with closing(run_tasks(_tasks(sweep, todo), scheduler, workers)) as results:
            for n, result in enumerate(results, start=1):
                journal.add(result)
                if shown:
                    stream.write(f"\rpoint {len(done) + n} of {len(points)}")
                    stream.flush()
    finally:
        journal.close()
        if shown:
            stream.write("\n")
    journal.finish()
    failed = sum(1 for row in journal.rows.values() if row[-2] != "ok")
    summary = SweepSummary(len(points), len(todo), failed, journal.path)
    if sweep.sobol is None:
        return summary
    from . import sobol
    try:
        result = sobol.indices(sweep, journal.rows)
    except sobol.SobolError as exc:
        return dataclasses.replace(summary, note=str(exc))
    sobol.write(sweep, result, out, plots)
    return dataclasses.replace(summary, sobol=out / "sobol.json")
