"""What C code writes to standard error (file descriptor 2), captured instead of printed raw.

SUNDIALS' messages (IDAS's "The linesearch algorithm failed ...") reach the user two ways:
CasADi's Python bindings pass its output streams to ``sys.stderr``, and C code may write to fd 2
itself.  ``CapturedStderr`` takes both for the duration of a block -- ``sys.stderr`` replaced by a
buffer, fd 2 pointed at a temporary file -- so that a solver's chatter ends in the report of a
failure, not on the user's terminal.  One file serves every block; entering costs a few
system calls (about 10 microseconds), small beside an IDAS call.
"""
from __future__ import annotations

import io
import os
import sys
import tempfile

__all__ = ["CapturedStderr"]


class CapturedStderr:
    """``with captured: ...`` sends fd 2 to a file; ``captured.text`` is what the last block wrote."""

    def __init__(self):
        self._file = tempfile.TemporaryFile(mode="w+b")
        self._saved = None
        self._python = None
        self.text = ""

    def close(self):
        """Close the file (also when the object goes: no open file is left to the collector)."""
        if not self._file.closed:
            self._file.close()

    __del__ = close

    def __enter__(self):
        sys.stderr.flush()
        self._file.seek(0)
        self._file.truncate()
        self._saved = os.dup(2)
        os.dup2(self._file.fileno(), 2)
        self._python, sys.stderr = sys.stderr, io.StringIO()
        return self

    def __exit__(self, *exc):
        python, sys.stderr = sys.stderr.getvalue(), self._python
        os.dup2(self._saved, 2)
        os.close(self._saved)
        self._saved = None
        self._file.seek(0)
        self.text = (python + self._file.read().decode(errors="replace")).strip()
        return False

    def close(self):
        self._file.close()
