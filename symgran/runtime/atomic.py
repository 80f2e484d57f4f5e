"""Files that appear whole or not at all: written under a temporary name, renamed when complete.

An interrupted or failed write leaves the earlier file (if any) as it was, never a shorter one
that looks complete.
"""
from __future__ import annotations

import os
from contextlib import contextmanager
from pathlib import Path

__all__ = ["atomic_path"]


@contextmanager
def atomic_path(path):
    """Yield a temporary path beside ``path``; when the block completes it is flushed to disk and
    renamed to ``path`` (atomically on one file system); when the block raises, it is removed."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        yield tmp
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
