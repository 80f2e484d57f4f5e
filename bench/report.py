"""bench/results.json as Markdown: the "Latest results" section of docs/performance.md.

Every figure comes from the JSON that a full run of ``bench/run.py`` wrote; the targets are
judged on those numbers, so the page says what was measured and nothing else.
"""
from __future__ import annotations

import re
from pathlib import Path

HEADING = "## Latest results"
INTRO = "Rendered from bench/results.json by `python bench/run.py --markdown`."


def _f(v, spec=".3g"):
    return "–" if v is None else format(v, spec)


def _row(cells):
    return "| " + " | ".join(str(c) for c in cells) + " |"


def _table(header, rows):
    return "\n".join([_row(header), _row(["---"] * len(header)), *(_row(r) for r in rows)])


def targets(results) -> list[tuple[str, str, bool | None]]:
    """(target, measured, met) for each target of docs/performance.md; met None when not measured."""
    out = []
    proc = [r for r in results.get("end_to_end", []) if r["figure"].startswith("symgran paper all (process)")
            and not r["plots"]]
    warm = min((r["seconds"] for r in proc), default=None)
    out.append(("`symgran paper all --no-plots` warm ≤ 0.6 s", f"{_f(warm)} s", None if warm is None else warm <= 0.6))
    fresh = next(iter(results.get("fresh_install", [])), None)
    ratio = None if fresh is None else fresh["first_over_warm"]
    out.append(("its first run after install ≤ 2× warm",
                "–" if fresh is None else f"{_f(fresh['first_run_seconds'])} s / {_f(fresh['warm_seconds'])} s = "
                                          f"{_f(ratio)}×", None if ratio is None else ratio <= 2.0))
    together = next((r for r in results.get("comparison", []) if r["figure"] == "together"), None)
    r50 = None if together is None else together["ratio"]
    out.append(("Figs. 1, 3, 4, 6 ≥ 50× the hand-written code at equal accuracy", f"{_f(r50)}×",
                None if r50 is None else (r50 >= 50 and together["equal_accuracy"])))
    at = [r for r in results.get("evaluations", []) if r["what"] == "rhs_dfdx" and r["N"] == 10 ** 5]
    best = min((r[k] for r in at for k in ("generated_c_ns_per_point", "generated_c_reused_ns_per_point",
                                           "generated_c_threads_ns_per_point") if r.get(k) is not None), default=None)
    out.append(("compiled rhs + ∂f/∂x ≤ 0.5 µs per point at N = 10⁵", f"{_f(None if best is None else best / 1e3)} µs",
                None if best is None else best <= 500))
    steps = [r for r in results.get("implicit_step", []) if r["N"] == 10 ** 5]
    step = min((r[k] for r in steps for k in ("fused_c_us_per_point", "fused_c_threads_us_per_point")
                if r.get(k) is not None), default=None)
    out.append(("implicit step with tangent ≤ 3 µs per point at N = 10⁵", f"{_f(step)} µs",
                None if step is None else step <= 3.0))
    long = results.get("long_paths", [])
    proc = next((r for r in long if "process" in r["what"] and r["steps"] == 2000), None)
    out.append(("1 000 shear-reversal cycles (2 000 steps) as a process ≤ 1.5 s",
                f"{_f(None if proc is None else proc['seconds'])} s", None if proc is None else proc["seconds"] <= 1.5))
    per = [r["ms_per_step"] for r in long if "ms_per_step" in r]
    spread = None if len(per) < 3 else max(per) / min(per) - 1
    out.append(("cost per step for 100, 1 000, 10 000 steps constant within 20 %",
                "–" if spread is None else f"{', '.join(_f(v) for v in per)} ms (spread {100 * spread:.0f} %)",
                None if spread is None else spread <= 0.2))
    return out


def render(results) -> str:
    parts = [HEADING, "", INTRO, "", f"Machine: {results.get('machine', '?')}."]
    parts += ["", "**Targets**", "", _table(["target", "measured", "met"],
                                            [(t, v, {True: "yes", False: "**no**", None: "not measured"}[m])
                                             for t, v, m in targets(results)])]
    ev = [r for r in results.get("evaluations", []) if r["N"] > 1]
    if ev:
        parts += ["", "**Batches** [ns per point]", "", _table(
            ["", "N", "numpy", "CasADi SX", "CasADi C", "generated C", "generated C, out=", "generated C, threads"],
            [(r["what"], r["N"], _f(r["numpy_ns_per_point"]), _f(r["casadi_sx_ns_per_point"]),
              _f(r.get("compiled_ns_per_point")), _f(r.get("generated_c_ns_per_point")),
              _f(r.get("generated_c_reused_ns_per_point")), _f(r.get("generated_c_threads_ns_per_point")))
             for r in ev])]
    st = results.get("implicit_step", [])
    if st:
        parts += ["", "**Implicit step with tangent** [µs per point]", "", _table(
            ["N", "numpy", "fused C", "fused C, threads"],
            [(r["N"], _f(r["us_per_point"]), _f(r.get("fused_c_us_per_point")),
              _f(r.get("fused_c_threads_us_per_point"))) for r in st])]
    e2e = results.get("end_to_end", [])
    if e2e:
        parts += ["", "**End to end** [s]", "", _table(
            ["", "plots", "processes", "seconds"],
            [(r["figure"], "yes" if r["plots"] else "no", r.get("jobs", ""), _f(r["seconds"])) for r in e2e])]
    long = results.get("long_paths", [])
    if long:
        parts += ["", "**Long cyclic paths** (shear reversals of 0.05 s, one `[[step]]` with `repeat`)", "",
                  _table(["", "seconds", "ms per step"],
                         [(r["what"], _f(r["seconds"]), _f(r.get("ms_per_step"))) for r in long])]
    for r in results.get("fresh_install", []):
        parts += ["", f"**After a fresh install** ({_f(r['install_seconds'])} s to install): {r['figure']}: first run "
                      f"{_f(r['first_run_seconds'])} s, warm {_f(r['warm_seconds'])} s; compiled at first run: "
                      f"{', '.join(r['compiled_at_first_run']) or 'nothing'}."]
    cmp_rows = results.get("comparison", [])
    if cmp_rows:
        rows = []
        for r in cmp_rows:
            rows.append((r["figure"], _f(r["symgran_seconds"]), _f(r.get("symgran_sx_seconds")),
                         _f(r.get("symgran_error")), _f(r.get("symgran_rtol"), ".0e"),
                         _f(r.get("handwritten_seconds")) if "handwritten_failure" not in r
                         else r["handwritten_failure"][:50], _f(r.get("handwritten_error")),
                         _f(r.get("handwritten_rtol"), ".0e"), _f(r.get("ratio"))))
        parts += ["", "**Against the hand-written code, at equal accuracy** [s]", "", _table(
            ["", "symgran", "on SX", "its error", "its rtol", "hand-written", "its error", "its rtol", "ratio"], rows)]
    return "\n".join(parts) + "\n"


def write(results, doc: Path) -> Path:
    """Replace everything from HEADING to the end of ``doc`` with ``render(results)``."""
    text = Path(doc).read_text()
    m = re.search(rf"^{re.escape(HEADING)}\s*$", text, re.M)
    if m is None:
        raise ValueError(f"{doc}: no '{HEADING}' section to render into")
    Path(doc).write_text(text[:m.start()] + render(results))
    return Path(doc)
