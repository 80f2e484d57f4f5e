"""CSV rows of floats, each as repr(float), formatted in compiled C (``shortest_decimal.c``).

CPython spends about 0.35 us per float on repr, which made the CSV most of a paper
example's time.  The C formatter writes the same bytes (the shortest round-trip
decimal, in repr's layout) about ten times faster.  Its power-of-5 tables are
computed exactly with Python integers and put in front of the C source
(``symgran.native.sources``); the package build compiles it once, at install.  Without a C
compiler (or without ``unsigned __int128``), ``csv_rows`` returns None, with one
warning, and the caller formats in Python.
"""
from __future__ import annotations

import ctypes
import functools
import warnings

import numpy as np

__all__ = ["csv_rows", "repr_many"]

@functools.lru_cache(maxsize=None)
def _library():
    """The formatter built at install (``symgran.native.sources``) when its bytes match the record the
    build wrote beside it, else compiled into the cache now."""
    from .compile import CompileError, compile_source, load_library
    from ..native.sources import CSV_STEM, HERE, csv_formatter_text, installed_library, record_mismatch
    installed = installed_library(HERE, CSV_STEM)
    if installed is not None:
        # checked before dlopen: a truncated library may crash the interpreter (SIGBUS) as it loads
        why = record_mismatch(installed)
        if why is not None:
            warnings.warn(f"symgran: {installed} {why}; it is not loaded: the CSV formatter is compiled into the "
                          f"cache instead (`pip install -e .`, or reinstalling symgran, builds it again with its "
                          f"record)", RuntimeWarning, stacklevel=3)
            installed = None
    try:
        lib = load_library(installed or compile_source(csv_formatter_text(), CSV_STEM))
    except CompileError as exc:
        warnings.warn(f"symgran: {exc}; CSV values are formatted in Python instead (slower)", RuntimeWarning,
                      stacklevel=3)
        return None
    lib.sg_csv_rows.restype = ctypes.c_long
    lib.sg_csv_rows.argtypes = [ctypes.c_void_p, ctypes.c_long, ctypes.c_long, ctypes.c_char_p, ctypes.c_long,
                                ctypes.c_void_p, ctypes.c_long]
    lib.sg_repr_many.restype = None
    lib.sg_repr_many.argtypes = [ctypes.c_void_p, ctypes.c_long, ctypes.c_void_p, ctypes.c_void_p]
    return lib


def csv_rows(table, prefix: str = "", threads: int = 1) -> list | None:
    """``prefix`` + the row's values as repr, joined by ',', + CRLF, for every row: a list of bytes-like
    views, in order (write each to a binary file); None without C.

    With ``threads`` > 1 a large table is cut into that many blocks of rows, formatted concurrently
    (ctypes releases the GIL), each into its own buffer: the views are the blocks.
    """
    lib = _library()
    if lib is None:
        return None
    a = np.ascontiguousarray(table, dtype=np.float64)
    if a.ndim != 2:
        raise ValueError(f"csv_rows: a table of rows is 2-D, got shape {a.shape}")
    if int(threads) < 1:
        raise ValueError(f"csv_rows: threads = {threads!r} must be an integer >= 1")
    p = prefix.encode()
    k = max(1, min(int(threads), a.shape[0] // _MIN_ROWS_PER_THREAD))
    edges = [a.shape[0] * j // k for j in range(k + 1)]

    def block(lo, hi):
        cap = (hi - lo) * (len(p) + 33 * a.shape[1] + 2)
        buf = np.empty(max(cap, 1), dtype=np.uint8)
        n = lib.sg_csv_rows(a[lo:hi].ctypes.data, hi - lo, a.shape[1], p, len(p), buf.ctypes.data, cap)
        if n < 0:
            raise RuntimeError("csv_rows: output buffer too small (a bug)")
        return memoryview(buf)[:n]

    if k == 1:
        return [block(0, a.shape[0])]
    from concurrent.futures import ThreadPoolExecutor        # only with threads: it costs 10 ms to import
    with ThreadPoolExecutor(k) as pool:
        return list(pool.map(block, edges[:-1], edges[1:]))


_MIN_ROWS_PER_THREAD = 2000   # below this a thread costs more than it formats


def repr_many(values) -> list | None:
    """[repr(v) for v in values] by the C formatter (for tests); None without C."""
    lib = _library()
    if lib is None:
        return None
    v = np.ascontiguousarray(values, dtype=np.float64).ravel()
    out = ctypes.create_string_buffer(32 * max(v.size, 1))
    lengths = np.zeros(v.size, dtype=np.intc)
    lib.sg_repr_many(v.ctypes.data, v.size, out, lengths.ctypes.data)
    raw = out.raw
    return [raw[32 * i:32 * i + int(k)].decode() for i, k in enumerate(lengths)]
