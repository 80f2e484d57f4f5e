"""The compiled CSV formatter writes exactly repr(float), and the CSV is the same bytes either way."""
import ctypes

import numpy as np
import pytest

import symgran.runtime.fast_csv as fast_csv
from symgran.runtime.compile import compile_source

SPECIAL = [0.0, -0.0, np.inf, -np.inf, np.nan, 5e-324, -5e-324, 2.2250738585072014e-308, 2.225073858507201e-308,
           1.7976931348623157e308, 1.0, 0.1, 0.2, 0.3, 1 / 3, 2 / 3, 1e16, 1e15, 9999999999999998.0,
           1234567890123456.0, 12345678901234567.0, 1e-4, 1e-5, 0.0001234, 123.456, 100.0, 1e22, 1e23,
           9007199254740992.0, 9007199254740993.0, 0.5, 2.5, 1e300, 1e-300, 1.5e-310, 4.35e-320, 123e-310,
           2.0 ** 63, 2.0 ** -1022, 5e-7, 0.758618, 7.09029e-5]


def _values(n, seed=0):
    """Special values, random bit patterns (every exponent, both signs), and short decimals."""
    rng = np.random.default_rng(seed)
    bits = rng.integers(0, 2 ** 63, size=n, dtype=np.uint64) | (rng.integers(0, 2, size=n, dtype=np.uint64)
                                                                << np.uint64(63))
    short = np.concatenate([np.round(rng.uniform(-1e6, 1e6, n // 4), int(rng.integers(0, 8))),
                            rng.integers(-10 ** 9, 10 ** 9, n // 4).astype(float),
                            10.0 ** rng.integers(-320, 308, n // 8),
                            rng.uniform(0, 1, n // 4) * 10.0 ** rng.integers(-30, 30, n // 4)])
    return np.concatenate([SPECIAL, bits.view(np.float64), short])


def _mismatches(got, values):
    return [(v, g, repr(float(v))) for v, g in zip(values, got) if g != repr(float(v))]


def test_the_c_formatter_is_repr_on_every_kind_of_double():
    values = _values(400_000)
    got = fast_csv.repr_many(values)
    assert got is not None
    assert _mismatches(got, values) == []


def test_a_broken_formatter_is_caught(tmp_path, monkeypatch):
    """Move the switch to exponent form by one place: the same comparison must fail."""
    monkeypatch.setenv("SYMGRAN_CACHE", str(tmp_path))
    from symgran.native.sources import csv_formatter_text
    src = csv_formatter_text()
    assert src.count("decpt > 16") == 1
    lib = ctypes.CDLL(str(compile_source(src.replace("decpt > 16", "decpt > 15"), "broken")))
    values = np.array([1234567890123456.0, 0.5, 1e16])
    out = ctypes.create_string_buffer(32 * 3)
    lengths = np.zeros(3, dtype=np.intc)
    lib.sg_repr_many(ctypes.c_void_p(values.ctypes.data), ctypes.c_long(3), out, ctypes.c_void_p(lengths.ctypes.data))
    got = [out.raw[32 * i:32 * i + int(k)].decode() for i, k in enumerate(lengths)]
    assert [m[0] for m in _mismatches(got, values)] == [1234567890123456.0]


def test_csv_rows_are_the_python_rows():
    table = _values(3000, seed=1)[:2990].reshape(-1, 13)
    expected = "".join('"a,b",' + ",".join(map(repr, row)) + "\r\n" for row in table.tolist()).encode()
    assert b"".join(fast_csv.csv_rows(table, '"a,b",')) == expected
    with pytest.raises(ValueError, match="2-D"):
        fast_csv.csv_rows(table.ravel())
    with pytest.raises(ValueError, match="threads = 0 must be an integer >= 1"):
        fast_csv.csv_rows(table, threads=0)


def test_threaded_csv_rows_are_the_same_bytes_in_blocks():
    table = _values(30000, seed=2)[:30000].reshape(-1, 5)  # 6000 rows: three blocks of 2000
    one = fast_csv.csv_rows(table, "c,")
    three = fast_csv.csv_rows(table, "c,", threads=3)
    assert len(one) == 1 and len(three) == 3
    assert b"".join(three) == bytes(one[0])
    assert all(bytes(b).endswith(b"\r\n") and bytes(b).startswith(b"c,") for b in three)


def test_trajectory_csv_is_the_same_bytes_with_and_without_c(model, tmp_path, monkeypatch):
    from symgran.examples.paper import fig3
    tr = next(iter(fig3(model, samples=300).values()))
    tr.write_csv(tmp_path / "c.csv", curve="x")
    monkeypatch.setattr(fast_csv, "csv_rows", lambda table, prefix="", threads=1: None)
    tr.write_csv(tmp_path / "py.csv", curve="x")
    assert (tmp_path / "c.csv").read_bytes() == (tmp_path / "py.csv").read_bytes()


def test_without_a_compiler_the_csv_is_formatted_in_python_and_says_so(no_compiled_c):
    fast_csv._library.cache_clear()
    try:
        with pytest.warns(RuntimeWarning, match="CSV values are formatted in Python"):
            assert fast_csv.csv_rows(np.ones((2, 2))) is None
    finally:
        fast_csv._library.cache_clear()
