"""``sweep.csv``: one row per point, appended as results arrive, sorted when the sweep ends.

Columns: ``point`` (its index in the grid), the varied constants by name, each reported value by
name, ``status`` (``ok`` or ``failed``) and ``message``.  Numbers are written by ``repr`` (the
shortest text that reads back to the same double), so the file does not depend on which worker
computed a row or when.  Each row is flushed as it is written: an interrupted sweep keeps every
row done, and ``--resume`` reads them (a last row cut off mid-line is dropped) and runs only the
rest.  At the end the file is rewritten sorted by point, whole or not at all, so a finished sweep
has the same bytes whatever the scheduler and the order the results came in.
"""
from __future__ import annotations

import csv
import io
from pathlib import Path

from ..runtime.atomic import atomic_path
from .point import Result

__all__ = ["Journal", "JournalError"]


class JournalError(ValueError):
    """An existing sweep.csv that belongs to another sweep (its columns or constants differ)."""


def _text(value):
    return "" if value is None else repr(float(value))


class Journal:
    def __init__(self, path, names, report_names):
        self.path = Path(path)
        self.header = ["point", *names, *report_names, "status", "message"]
        self.rows = {}           # point -> the row's fields, as text
        self._fh = None

    def row(self, result: Result):
        return [str(result.index), *(_text(v) for _, v in result.constants), *(_text(v) for v in result.values),
                result.status, result.message]

    def resume(self, points):
        """Read the rows already done (checking they are this sweep's), keep the file for appending."""
        if not self.path.exists():
            return self.start()
        text = self.path.read_text(encoding="utf-8")
        complete = text[:text.rfind("\n") + 1]                 # a row cut off mid-line is dropped
        lines = list(csv.reader(io.StringIO(complete)))
        if not lines or lines[0] != self.header:
            raise JournalError(f"{self.path}: its columns are not this sweep's ({', '.join(self.header)}); "
                               f"remove it or choose another --out")
        for fields in lines[1:]:
            if len(fields) != len(self.header) or not fields[0].isdigit() or int(fields[0]) >= len(points):
                raise JournalError(f"{self.path}: row {fields[:1]} is not one of this sweep's {len(points)} points")
            k = int(fields[0])
            expected = [_text(points[k][name]) for name in self.header[1:1 + len(points[k])]]
            if fields[1:1 + len(expected)] != expected:
                raise JournalError(f"{self.path}: point {k} was run with other constants ({fields[1:1 + len(expected)]}"
                                   f" against {expected}); remove it or choose another --out")
            self.rows[k] = fields
        with open(self.path, "w", encoding="utf-8", newline="") as fh:     # without the cut-off row
            fh.write(complete)
        self._fh = open(self.path, "a", encoding="utf-8", newline="")
        return set(self.rows)

    def start(self):
        self._fh = open(self.path, "w", encoding="utf-8", newline="")
        csv.writer(self._fh, lineterminator="\n").writerow(self.header)
        self._fh.flush()
        return set()

    def add(self, result: Result):
        fields = self.row(result)
        self.rows[result.index] = fields
        csv.writer(self._fh, lineterminator="\n").writerow(fields)
        self._fh.flush()

    def close(self):
        if self._fh is not None:
            self._fh.close()
            self._fh = None

    def finish(self):
        """Rewrite the rows sorted by point, atomically."""
        self.close()
        with atomic_path(self.path) as tmp:
            with open(tmp, "w", encoding="utf-8", newline="") as fh:
                writer = csv.writer(fh, lineterminator="\n")
                writer.writerow(self.header)
                for k in sorted(self.rows):
                    writer.writerow(self.rows[k])
