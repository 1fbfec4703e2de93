"""A mutant that is a set of files (FBX, .blend, USD), laid out as the glTF mutants are::

    root/src/<entry>          the source under test, with its side files
    root/outside/<canaries>   files the source must never reach (watched by :mod:`fuzz.os_watch`)

File contents may hold the placeholders ``@CANARY_ABS@``, ``@OUTSIDE_ABS@`` and ``@SRC_ABS@``
(filled in when written, so that a hostile path can name this run's own canary), or be a function
of those substitutions (a binary FBX, whose string lengths change with them). The command runs
with ``outside/`` as its working directory, so that a lookup relative to it lands on a canary too.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

CANARY_ABS = "@CANARY_ABS@"
OUTSIDE_ABS = "@OUTSIDE_ABS@"
SRC_ABS = "@SRC_ABS@"

Content = bytes | Callable[[dict[str, str]], bytes] | tuple | None


@dataclass
class FileMutant:
    """files: name in src/ → bytes, a function of the substitutions, ``None`` (a directory),
    ("symlink", target) or ("fifo",). outside: name in outside/ → bytes; the first is
    ``@CANARY_ABS@``."""

    seed: int
    base: str
    entry: str
    files: dict[str, Content]
    outside: dict[str, bytes]
    family: str
    mutations: list[str] = field(default_factory=list)

    @property
    def entry_name(self) -> str:
        return self.entry

    def describe(self) -> str:
        return f"seed {self.seed}, base {self.base}: " + "; ".join(self.mutations)

    def substitutions(self, root: Path) -> dict[str, str]:
        src, outside = root / "src", root / "outside"
        return {
            CANARY_ABS: str(outside / next(iter(self.outside))),
            OUTSIDE_ABS: str(outside),
            SRC_ABS: str(src),
        }

    def materialize(self, root: Path) -> Path:
        """Write the mutant under ``root``; returns the entry file's path."""
        src, outside = root / "src", root / "outside"
        src.mkdir(parents=True, exist_ok=True)
        outside.mkdir(parents=True, exist_ok=True)
        subs = self.substitutions(root)
        for name, data in self.outside.items():
            (outside / name).write_bytes(data)
        for name, what in self.files.items():
            p = src / name
            p.parent.mkdir(parents=True, exist_ok=True)
            if what is None:
                p.mkdir(exist_ok=True)
            elif isinstance(what, tuple) and what[0] == "symlink":
                target = what[1]
                for k, v in subs.items():
                    target = target.replace(k, v)
                os.symlink(target, p)
            elif isinstance(what, tuple) and what[0] == "fifo":
                os.mkfifo(p)
            elif callable(what):
                p.write_bytes(what(subs))
            else:
                p.write_bytes(fill(what, subs))
        return src / self.entry


def fill(data: bytes, subs: dict[str, str]) -> bytes:
    for k, v in subs.items():
        data = data.replace(k.encode(), v.encode())
    return data
