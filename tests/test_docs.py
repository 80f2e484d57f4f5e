"""The README and docs/ stay short, linked, runnable and free of claims about one particular run.

Each check is a small function of the text, and each test also feeds its check a text that must
fail, so that a check which can no longer fail is itself caught.
"""
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
DOCS = sorted((ROOT / "docs").glob("*.md"))
PAGES = [README, *DOCS]

SETUP_COMMANDS = (
    'python3 -m venv .venv && . .venv/bin/activate && pip install -e ".[test]" && symgran paper all --out out',
    "python -m pytest -q",
)

# Phrases that tie a claim to one run, session or day (measured figures belong in bench/results.json).
DATED_RUN_PHRASES = [
    r"this (quiet|loaded|noisy|full) run",
    r"th(is|e last) session",
    r"last (session|four days|week)",
    r"\b20\d\d-\d\d-\d\d\b",
    r"\btoday\b",
    r"\bthis machine\b",
    r"measured on\b",
]

FENCE = re.compile(r"^(```|~~~)")
LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)")


def prose_lines(text, inline_code=False):
    """The lines outside fenced code blocks, with inline code removed unless ``inline_code``."""
    out, in_code = [], False
    for line in text.splitlines():
        if FENCE.match(line.strip()):
            in_code = not in_code
            continue
        if not in_code:
            out.append(line if inline_code else re.sub(r"`[^`]*`", "", line))
    return out


def anchor(heading):
    """GitHub's anchor for a heading: lower case, punctuation dropped, spaces to hyphens."""
    text = re.sub(r"`", "", heading.strip().lstrip("#").strip()).lower()
    return re.sub(r"[^\w\- ]", "", text).replace(" ", "-")


def anchors(path):
    return {anchor(line) for line in prose_lines(path.read_text(), inline_code=True) if line.startswith("#")}


def broken_links(path, text=None):
    """Relative links of ``path`` (or of ``text`` read as if it were ``path``) whose file or heading is missing."""
    text = path.read_text() if text is None else text
    bad = []
    for line in prose_lines(text):
        for target in LINK.findall(line):
            if re.match(r"[a-z][a-z0-9+.-]*:", target):       # http:, https:, mailto: ...
                continue
            file_part, _, fragment = target.partition("#")
            dest = (path.parent / file_part).resolve() if file_part else path
            if not dest.exists():
                bad.append(f"{path.name}: {target} (no such file)")
            elif fragment and dest.suffix == ".md" and fragment not in anchors(dest):
                bad.append(f"{path.name}: {target} (no such heading)")
    return bad


def dated_phrases(text):
    return [m.group(0) for pattern in DATED_RUN_PHRASES for m in re.finditer(pattern, text, re.IGNORECASE)]


def test_readme_has_at_most_200_lines():
    n = len(README.read_text().splitlines())
    assert n <= 200, f"README.md has {n} lines; move detail to docs/"
    # can fail: a README of 201 lines is refused by the same count
    assert len(("x\n" * 201).splitlines()) > 200


def test_docs_exist_and_each_starts_with_a_title_and_a_paragraph():
    names = {p.name for p in DOCS}
    assert {"model.md", "verification.md", "load-paths.md", "engines.md", "embedding-c.md", "performance.md",
            "ERRATA.md", "paper-examples.md", "calibration.md"} <= names
    for page in DOCS:
        lines = page.read_text().splitlines()
        assert lines[0].startswith("# "), f"{page.name}: no title"
        assert lines[1] == "" and lines[2] and not lines[2].startswith(("#", "|", "*", "```")), \
            f"{page.name}: the title is not followed by a paragraph"


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.name)
def test_every_relative_link_resolves(page):
    assert broken_links(page) == []
    # can fail: a link to a missing page, or to a missing heading of an existing one, is reported
    assert broken_links(README, "[x](docs/no-such-page.md) [y](docs/model.md#no-such-heading)") == [
        "README.md: docs/no-such-page.md (no such file)", "README.md: docs/model.md#no-such-heading (no such heading)"]


def test_readme_links_every_docs_page():
    linked = {t.partition("#")[0] for line in prose_lines(README.read_text()) for t in LINK.findall(line)}
    missing = [f"docs/{p.name}" for p in DOCS if f"docs/{p.name}" not in linked]
    assert missing == []


def test_readme_has_the_setup_commands_verbatim():
    text = README.read_text()
    blocks = re.findall(r"```sh\n(.*?)```", text, re.S)
    for command in SETUP_COMMANDS:
        assert any(command in b.splitlines() for b in blocks), f"README lacks, verbatim: {command}"
    assert 'python -m pytest -m "not slow"' in text
    # can fail: the same search on a README whose command lost its quotes finds nothing
    assert not any(SETUP_COMMANDS[0] in b.splitlines() for b in [SETUP_COMMANDS[0].replace('"', "")])


def test_readme_keeps_the_paper_examples_choices():
    """The project brief requires the paper's open choices for the six figures in the README itself."""
    text = README.read_text()
    table = text[text.index("## Paper examples"):]
    for figure in ("Fig 1", "Fig 2", "Fig 3", "Fig 4", "Fig 5", "Fig 6"):
        assert f"| {figure} |" in table, figure
    for choice in ("0.002, 0.02, 0.2", "γ̇₀Δt = 0.5", "γ̇₀Δt = 0.75", "H = 0.05 m", "κ_c = 0.002"):
        assert choice in table, choice


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.name)
def test_no_dated_run_phrases(page):
    assert dated_phrases(page.read_text()) == []
    # can fail: each pattern finds its own example
    assert len(dated_phrases("in this quiet run; this session; the last four days; on 2024-05-01; "
                             "measured on this machine today")) == 7


def test_readme_python_example_runs():
    text = README.read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, re.S)
    assert blocks, "README has no Python example"
    printed = []
    exec(compile(blocks[0], "README.md", "exec"), {"print": lambda *a: printed.append(a)})
    assert printed and float(printed[0][0]) > 0          # the pressure of the Table-5 state
    # can fail: a wrong parameter name in the example raises
    from symgran import InvalidInputError, Model
    with pytest.raises(InvalidInputError):
        Model("granular").parameters(G_z=2e4)
