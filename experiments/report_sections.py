"""The sections experiment scripts own in RESULTS.md, between ``<!-- NAME:begin -->`` and
``<!-- NAME:end -->`` markers: written by their script (lasa.py, block_demos.py,
optimizers.py), kept by run_all.py's report stage."""

from __future__ import annotations

import re
from pathlib import Path

__all__ = ["replace_section", "kept_sections"]


def replace_section(path: Path, begin: str, end: str, lines: list[str], label: str) -> None:
    """Write ``lines`` (which start with ``begin`` and end with ``end``) into ``path`` in place
    of the section between those markers, or append them when the file has none."""
    text = path.read_text() if path.exists() else ""
    block = "\n".join(lines)
    if begin in text and end in text:
        a, b = text.index(begin), text.index(end) + len(end)
        text = text[:a] + block + text[b:]
    else:
        text = text.rstrip("\n") + "\n\n" + block + "\n"
    path.write_text(text)
    print(f"wrote the {label} section of {path}")


def kept_sections(text: str) -> list[str]:
    """Every marked section of ``text``, each preceded by a blank line (report lines)."""
    out: list[str] = []
    for m in re.finditer(r"<!-- ([\w-]+):begin -->.*?<!-- \1:end -->", text, re.S):
        out += ["", m.group(0)]
    return out
