"""A one-line progress bar for long runs; silent unless the stream is a terminal."""
from __future__ import annotations

import sys

__all__ = ["Progress"]


class Progress:
    def __init__(self, total_time, stream=None, enabled=None, width=30):
        self.stream = sys.stderr if stream is None else stream
        isatty = getattr(self.stream, "isatty", lambda: False)
        self.enabled = bool(isatty()) if enabled is None else bool(enabled)
        self.total, self.width = float(total_time), width

    def update(self, t, label=""):
        if not self.enabled:
            return
        frac = min(max(t / self.total, 0.0), 1.0) if self.total > 0 else 1.0
        filled = int(round(frac * self.width))
        self.stream.write(f"\r[{'#' * filled}{'.' * (self.width - filled)}] {100 * frac:5.1f} %  t = {t:.6g} s  "
                          f"{label[:40]:40s}")
        self.stream.flush()

    def close(self):
        if self.enabled:
            self.stream.write("\n")
            self.stream.flush()
