"""Line numbers of a TOML path's tables and keys, found in one pass over its text.

``tomllib`` keeps no positions, so error messages find them here: each ``[[step]]`` header
(``[[step.step]]`` inside a repeat, ``[[step.step.step]]`` inside a nested one) gets its index
path -- (2,) for the third top-level step, (2, 0) for the first step of its body -- and the
line of each key written under it; each ``[section]`` gets the lines of its keys.  Built once
per file, so a path of 10 000 steps costs one pass, not one scan per step.
"""
from __future__ import annotations

import re

__all__ = ["Positions"]

_ARRAY = re.compile(r"\s*\[\[\s*([A-Za-z0-9_.\s]+?)\s*\]\]")
_TABLE = re.compile(r"\s*\[\s*([A-Za-z0-9_.\s]+?)\s*\]")
_KEY = re.compile(r"\s*([A-Za-z0-9_\"'.-]+)\s*=")


class Positions:
    def __init__(self, lines=()):
        self.steps = {}            # index path -> (header line, {key: line})
        self.sections = {None: (None, {})}   # section name (None: top level) -> (header line, {key: line})
        counts = {}                # index path of the parent -> number of [[...step]] tables seen in it
        current = self.sections[None][1]
        stack = ()                 # index path of the [[step]] table being read
        for number, text in enumerate(lines, start=1):
            m = _ARRAY.match(text)
            if m:
                parts = [p.strip() for p in m.group(1).split(".")]
                if all(p == "step" for p in parts):
                    parent = stack[:len(parts) - 1]
                    index = counts.get(parent, 0)
                    counts[parent] = index + 1
                    stack = parent + (index,)
                    self.steps[stack] = (number, {})
                    current = self.steps[stack][1]
                else:
                    current = {}
                continue
            m = _TABLE.match(text)
            if m:
                name = m.group(1).strip()
                self.sections[name] = (number, {})
                current = self.sections[name][1]
                continue
            m = _KEY.match(text)
            if m and m.group(1) not in current:
                current[m.group(1)] = number

    def step_line(self, index, key=None):
        """The line of ``key`` in the step at ``index`` (an index path), else of its header; None if unknown."""
        found = self.steps.get(tuple(index))
        if found is None:
            return None
        header, keys = found
        return keys.get(key, header) if key is not None else header

    def section_line(self, section, key=None):
        """The line of ``key`` in [section] (None: the top level), else of the header; None if unknown."""
        found = self.sections.get(section)
        if found is None:
            return None
        header, keys = found
        return keys.get(key) if key is not None else header
