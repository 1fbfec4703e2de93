"""bench/_docs.py: benches that share a Markdown document replace their own sections only."""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))

from _docs import split_sections, write_sections

DOC = """# Benchmarks

Intro.

## Bake

old bake

## Crowd

old crowd
```sh
## not a heading: a comment in a shell block
```

## Reading the crowd numbers

written by hand
"""


def test_a_section_is_replaced_in_place_and_the_others_kept(tmp_path):
    path = tmp_path / "b.md"
    path.write_text(DOC)
    write_sections(path, "## Crowd\n\nnew crowd\n")
    pre, parts = split_sections(path.read_text())
    assert pre.strip() == "# Benchmarks\n\nIntro."
    assert [h for h, _ in parts] == ["## Bake", "## Crowd", "## Reading the crowd numbers"]
    assert "new crowd" in parts[1][1] and "old crowd" not in path.read_text()
    assert "written by hand" in parts[2][1] and "old bake" in parts[0][1]


def test_a_whole_document_keeps_the_sections_other_benches_wrote(tmp_path):
    path = tmp_path / "b.md"
    path.write_text(DOC)
    write_sections(path, "# Bake benchmarks\n\nNew intro.\n\n## Bake\n\nnew bake\n\n## Regenerate\n\ncmd\n")
    text = path.read_text()
    pre, parts = split_sections(text)
    assert pre.strip() == "# Bake benchmarks\n\nNew intro."
    assert [h for h, _ in parts] == ["## Bake", "## Crowd", "## Reading the crowd numbers", "## Regenerate"]
    assert "## not a heading" in parts[1][1]  # inside the fence: part of the crowd section
    assert "old bake" not in text and "new bake" in text


def test_a_new_document_is_written(tmp_path):
    path = tmp_path / "docs" / "new.md"
    write_sections(path, "## Only\n\nbody\n")
    assert path.read_text() == "## Only\n\nbody\n"
