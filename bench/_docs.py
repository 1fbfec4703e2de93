"""Writing a bench's results into a Markdown document that other benches write into too.

A document is a preamble (everything before its first ``## `` heading) and sections, each from its
``## `` heading to the next. A bench writes the sections it produces: each replaces the section of
the same heading where the document has one, or is appended at the end; every other section stays
where it is, so benches sharing docs/benchmarks.md can run in any order. A heading inside a fenced
code block is text, not a heading.
"""

from __future__ import annotations

from pathlib import Path


def split_sections(text: str) -> tuple[str, list[tuple[str, str]]]:
    """text → (preamble, [(heading line, the section's text from that line)])."""
    preamble: list[str] = []
    parts: list[tuple[str, list[str]]] = []
    fenced = False
    for line in text.splitlines(keepends=True):
        if line.lstrip().startswith("```"):
            fenced = not fenced
        if not fenced and line.startswith("## "):
            parts.append((line.rstrip(), [line]))
        elif parts:
            parts[-1][1].append(line)
        else:
            preamble.append(line)
    return "".join(preamble), [(h, "".join(body)) for h, body in parts]


def _joined(pieces: list[str]) -> str:
    return "\n\n".join(p.strip("\n") for p in pieces if p.strip()) + "\n"


def write_sections(path: Path, text: str) -> None:
    """Write ``text``'s sections (and its preamble, when it has one) into the document at ``path``."""
    new_pre, new = split_sections(text)
    old_pre, old = split_sections(path.read_text(encoding="utf-8")) if path.exists() else ("", [])
    fresh = dict(new)
    placed: set[str] = set()
    pieces = [new_pre if new_pre.strip() else old_pre]
    for heading, body in old:
        if heading in fresh:
            if heading not in placed:
                pieces.append(fresh[heading])
                placed.add(heading)
        else:
            pieces.append(body)
    pieces += [body for heading, body in new if heading not in placed]
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(_joined(pieces), encoding="utf-8")
