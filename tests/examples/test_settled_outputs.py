"""The paper's figures stay where they were before the engines were simplified (issue 14).

``tests/data/settled_f00c19a/figN.csv.gz`` are the CSVs that ``symgran paper all --no-plots``
wrote at commit f00c19a once every step library of that design was built (its fourth and later
runs, which were identical to the byte), rounded to 12 significant digits.  Each figure written
now must stay within 1e-7 of them relative to each column's range (Fig. 6, whose 247 switches
between elastic and inelastic phases amplify the integrator's error, within 1e-5).  A held
column (Fig. 5's normal stresses and p, constant to 1e-11 of themselves) has no range to speak
of, so a column's scale is at least 1e-3 of its largest magnitude; ``det_B_minus_1`` is round-off
by construction and is held to 1e-10 absolutely (its own bound, 1e-8, is a run check).  φc of
(26) has an infinite slope at I = 0 (b_c < 1), so near a reversal of the block (I < 1e-6, about
150 of Fig. 6's 20 000 rows) a shift of the zero crossing by round-off moves it by 1e-4 of its
range; there it is not compared, and I itself is.
"""
from __future__ import annotations

import csv
import gzip
import io
from pathlib import Path

import numpy as np
import pytest

from symgran.examples.paper import run_figure
from symgran.runtime import Model

SETTLED = Path(__file__).resolve().parents[1] / "data" / "settled_f00c19a"
ROUND_OFF_COLUMNS = {"det_B_minus_1": 1e-10}
# column: (the column it is a non-Lipschitz function of, below which it is not compared)
ILL_CONDITIONED = {"phi_c": ("I", 1e-6)}
TOLERANCE = {"fig1": 1e-7, "fig2": 1e-7, "fig3": 1e-7, "fig4": 1e-7, "fig5": 1e-7, "fig6": 1e-5}


def read_table(text):
    rows = list(csv.reader(io.StringIO(text)))
    header, body = rows[0], rows[1:]
    numeric = [j for j, v in enumerate(body[0]) if _is_number(v)]
    labels = [tuple(r[j] for j in range(len(header)) if j not in numeric) for r in body]
    values = np.array([[float(r[j]) for j in numeric] for r in body])
    return [header[j] for j in numeric], labels, values


def _is_number(v):
    try:
        float(v)
        return True
    except ValueError:
        return False


def worst_relative_difference(reference_text, text):
    """max over columns of max|a - b| / (range of the reference column), and the column."""
    names, labels_ref, ref = read_table(reference_text)
    names_new, labels_new, new = read_table(text)
    assert names_new == names and labels_new == labels_ref and new.shape == ref.shape
    finite = np.isfinite(ref)
    assert np.array_equal(finite, np.isfinite(new)), "non-finite entries moved"
    worst, where = 0.0, None
    for j, name in enumerate(names):
        col = finite[:, j].copy()
        if name in ILL_CONDITIONED:
            other, below = ILL_CONDITIONED[name]
            col &= np.abs(ref[:, names.index(other)]) >= below
        if not col.any():
            continue
        d = np.abs(new[col, j] - ref[col, j]).max()
        if name in ROUND_OFF_COLUMNS:
            d = d * 1e-7 / ROUND_OFF_COLUMNS[name]         # in units of the 1e-7 tolerance
        else:
            scale = max(np.ptp(ref[col, j]), 1e-3 * np.abs(ref[col, j]).max())
            d = d / scale if scale > 0 else (np.inf if d > 0 else 0.0)
        if d > worst:
            worst, where = d, name
    return worst, where


@pytest.fixture(scope="module")
def figures(tmp_path_factory):
    out = tmp_path_factory.mktemp("figures")
    model = Model("granular")
    for fig in TOLERANCE:
        run_figure(fig, out, plots=False, model=model)
    return out


@pytest.mark.slow
@pytest.mark.parametrize("fig", sorted(TOLERANCE))
def test_figure_stays_within_its_tolerance_of_the_settled_output(figures, fig):
    reference = gzip.decompress((SETTLED / f"{fig}.csv.gz").read_bytes()).decode()
    worst, column = worst_relative_difference(reference, (figures / f"{fig}.csv").read_text())
    assert worst <= TOLERANCE[fig], f"{fig}: column {column} is {worst:.3g} of its range off the settled output"


def test_the_comparison_catches_a_change_of_one_entry_past_the_tolerance():
    reference = gzip.decompress((SETTLED / "fig4.csv.gz").read_bytes()).decode()
    names, _, values = read_table(reference)
    j = names.index("p")
    lines = reference.splitlines()
    row = lines[2000].split(",")
    col = lines[0].split(",").index("p")
    row[col] = format(float(row[col]) + 2e-7 * np.ptp(values[:, j]), ".17g")
    changed = "\n".join(lines[:2000] + [",".join(row)] + lines[2001:]) + "\n"
    worst, column = worst_relative_difference(reference, changed)
    assert column == "p" and 1.9e-7 < worst < 2.1e-7
    assert worst_relative_difference(reference, reference) == (0.0, None)
