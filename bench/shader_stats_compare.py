"""``bonevat shader-stats`` of a baseline commit beside the working tree's, table by table.

    python bench/shader_stats_compare.py [--against 01e4191] [--write docs/shader-stats.md]

shader-stats is deterministic (the same glslang and spirv-opt compile the same source to the same
SPIR-V), so one run of each version suffices: each runs in a child process importing that version's
``src/`` (bench/_baseline.py). Every row of the working tree's tables is shown with its fetches and
instructions before and after; ``--write`` replaces the comparison section at the end of the file
(written after ``bonevat shader-stats --write`` has written the tables themselves).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
from pathlib import Path

from _baseline import DEFAULT_BASELINE, sources
from _harness import markdown_table

SECTION = "## Before and after: the shader against the commit before the leaner shader"


def shader_stats(src: Path) -> str:
    """The Markdown that ``bonevat shader-stats`` prints, importing bonevat from ``src``."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(src), env.get("PYTHONPATH", "")])
    code = "import sys; from bonevat.cli import main; sys.exit(main(['shader-stats']))"
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True)
    return proc.stdout


def tables(text: str) -> list[tuple[str, list[str], list[list[str]]]]:
    """(caption, header, rows) of every Markdown table in ``text`` (caption: the paragraph above)."""
    out, caption, lines = [], "", text.splitlines()
    i = 0
    while i < len(lines):
        line = lines[i]
        if line.startswith("|") and i + 1 < len(lines) and lines[i + 1].startswith("|---"):
            head = [c.strip() for c in line.strip("|").split("|")]
            rows = []
            i += 2
            while i < len(lines) and lines[i].startswith("|"):
                rows.append([c.strip() for c in lines[i].strip("|").split("|")])
                i += 1
            out.append((caption, head, rows))
            caption = ""
            continue
        if line.strip():
            caption = line.strip()
        i += 1
    return out


def _numeric(name: str) -> bool:
    return "fetches" in name or "instructions" in name


def compare(before: str, after: str, label: str) -> str:
    """Each table of ``after`` with its numeric columns as ``before → after``."""
    parts = []
    old_tables = {caption: (head, rows) for caption, head, rows in tables(before)}
    for caption, head, rows in tables(after):
        old_head, old_rows = old_tables.get(caption, (head, []))
        keys = [i for i, h in enumerate(head) if not _numeric(h)]
        old_keys = [i for i, h in enumerate(old_head) if not _numeric(h)]
        old = {tuple(r[i] for i in old_keys): r for r in old_rows}
        lines = []
        for r in rows:
            o = old.get(tuple(r[i] for i in keys))
            cells = [r[i] for i in keys]
            for i, h in enumerate(head):
                if not _numeric(h):
                    continue
                was = o[old_head.index(h)] if o is not None and h in old_head else "–"
                cell = f"{was} → {r[i]}"
                if "instructions" in h and was not in ("–", "0"):
                    cell += f" ({int(r[i]) / int(was):.2f}×)"
                cells.append(cell)
            lines.append(cells)
        new_head = [head[i] for i in keys] + [f"{h}, {label}" for h in head if _numeric(h)]
        title = caption if caption else "Cost per vertex:"
        parts.append(
            title + "\n\n" + markdown_table(new_head, lines, right=set(range(len(keys), len(new_head))))
        )
    return "\n\n".join(parts)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--against", default=DEFAULT_BASELINE)
    ap.add_argument("--write", type=Path)
    args = ap.parse_args()
    srcs = sources(args.against)
    (before_label, before_src), (_, now_src) = srcs.items()
    sha = before_label.split("(")[1].rstrip(")")
    body = compare(shader_stats(before_src), shader_stats(now_src), f"{sha} → now")
    cmd = f"python bench/shader_stats_compare.py --against {args.against}"
    section = (
        f"{SECTION}\n\nCommit {sha} (before) and the working tree (now), both measured as above (`{cmd}`); "
        "the ratio is now / before.\n\n" + body
    )
    print(section)
    if args.write:
        text = args.write.read_text() if args.write.exists() else ""
        if SECTION in text:
            text = text[: text.index(SECTION)].rstrip() + "\n"
        args.write.write_text(text.rstrip() + "\n\n" + section + "\n")


if __name__ == "__main__":
    main()
