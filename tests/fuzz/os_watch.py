"""Which files of a folder any process opened, seen by the kernel (inotify), not by Python.

USD and Blender read files from C and C++, where Python's audit hook sees nothing. The oracle
watches ``outside/`` (the canaries and the command's working directory) with inotify
(``inotify_simple``, the test extra the USD containment tests use too) while the command runs:
every file opened there, by bonevat or by any process it started, is an outside read.
:func:`available` says whether it works here (Linux, inotify_simple installed).
"""

from __future__ import annotations

import os
import sys

try:
    import inotify_simple
except ImportError:  # not Linux, or the test extra is not installed
    inotify_simple = None


def available() -> bool:
    return inotify_simple is not None and sys.platform.startswith("linux")


class OpenWatch:
    """``with OpenWatch(folder) as w: ...`` then ``w.opened()``: names of files opened in it
    (directories listed there do not count: a listing reads no file's bytes)."""

    def __init__(self, folder: os.PathLike | str):
        self.folder = os.fspath(folder)
        self._inotify = None
        self._names: set[str] = set()

    def __enter__(self) -> OpenWatch:
        flags = inotify_simple.flags
        self._inotify = inotify_simple.INotify(nonblocking=True)
        self._inotify.add_watch(self.folder, flags.OPEN | flags.ACCESS)
        return self

    def _drain(self) -> None:
        for event in self._inotify.read(timeout=0):
            if event.name and not event.mask & inotify_simple.flags.ISDIR:
                self._names.add(event.name)

    def opened(self) -> list[str]:
        if self._inotify is not None:
            self._drain()
        return sorted(self._names)

    def __exit__(self, *exc) -> None:
        self._drain()
        self._inotify.close()
        self._inotify = None
