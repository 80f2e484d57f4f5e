"""A table of floats as CSV: a header, then each value as repr(float), the file whole or not at all.

The one writer of symgran's CSV files (a path's trajectory, a layer's series and profiles), so
that every file has the same layout: CRLF rows, the shortest exact round trip of each value
(``fast_csv``, the same bytes as repr), a field quoted only when it holds a comma, a quote or a
line break.
"""
from __future__ import annotations

import os

import numpy as np

__all__ = ["csv_field", "write_table"]


def csv_field(value) -> str:
    text = str(value)
    return '"' + text.replace('"', '""') + '"' if any(ch in text for ch in ',"\r\n') else text


def write_table(path, names, table, prefix="", mode="w", header=True):
    """The header ``names``, then the rows of ``table`` (rows, columns), each after ``prefix`` (the
    leading fields already written, with their comma, which ``names`` name first).  ``mode="w"``:
    the file appears whole or not at all; ``"a"`` appends."""
    if mode == "w":
        from .atomic import atomic_path
        with atomic_path(path) as tmp:
            write_table(tmp, names, table, prefix, "a", header)
        return
    from .fast_csv import csv_rows
    table = np.asarray(table, dtype=float)
    blocks = csv_rows(table, prefix, threads=os.cpu_count() or 1)
    if blocks is None:
        blocks = ["".join(prefix + ",".join(map(repr, row)) + "\r\n" for row in table.tolist()).encode()]
    with open(path, "ab") as fh:
        if header:
            fh.write((",".join(csv_field(c) for c in names) + "\r\n").encode())
        for block in blocks:
            fh.write(block)
