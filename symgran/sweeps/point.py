"""One point of a sweep: the load path run with some constants changed, reduced to its report.

``evaluate`` is what a worker runs, in this process (``sync``) or in another (Dask): it takes
only plain data -- the path's text, the model's name, the point's constants -- so a task pickles
small, and the model is loaded by name in the worker.  A failed run is a result too (status
``failed`` and the run's message), never a lost sweep.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from functools import lru_cache

__all__ = ["Task", "Result", "evaluate", "evaluate_all"]


@dataclass(frozen=True)
class Task:
    index: int
    path_text: str
    path_source: str
    engine: str | None
    constants: tuple            # ((name, value), ...) in the sweep's order
    reports: tuple              # spec.Report


@dataclass(frozen=True)
class Result:
    index: int
    constants: tuple
    values: tuple               # one per report (None where the run failed)
    status: str                 # "ok" or "failed"
    message: str = ""


@lru_cache(maxsize=8)
def _parsed(text, source):
    """The path of a text, parsed once per worker process: its steps keep their built integrators
    (``Step.sub_steps``), so the sweep's next point does not write them again."""
    from ..paths import parse_path
    return parse_path(text, source)


@lru_cache(maxsize=8)
def _model(name):
    """The model by name, loaded once per worker process (loading costs more than a short path)."""
    from ..runtime.model import Model
    return Model(name)


def evaluate(task: Task) -> Result:
    """Run the task's path with its constants; the reported values, or the failure's message."""
    from ..drivers import PathError
    from ..paths import run_path
    from ..paths.progress import Progress
    from ..runtime.validate import InvalidInputError
    try:
        path = _parsed(task.path_text, task.path_source)
        path = dataclasses.replace(path, parameters={**path.parameters, **dict(task.constants)})
        # no bar per run: the sweep shows its own, per point
        result = run_path(path, engine=task.engine, model=_model(path.model), progress=Progress(1.0, enabled=False))
        values = tuple(report.of(result.trajectory) for report in task.reports)
    except (PathError, InvalidInputError) as exc:
        return Result(task.index, task.constants, (None,) * len(task.reports), "failed",
                      " ".join(str(exc).split()))
    return Result(task.index, task.constants, values, "ok")



def evaluate_all(tasks) -> list:
    """``evaluate`` of each task, in order: one Dask task for a chunk of points."""
    return [evaluate(task) for task in tasks]
