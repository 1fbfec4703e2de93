"""Which files of a folder any process opened, seen by the kernel (inotify), not by Python.

USD and Blender read files from C and C++, where Python's audit hook sees nothing. The oracle
watches ``outside/`` (the canaries and the command's working directory) with inotify while the
command runs: every file opened there, by bonevat or by any process it started, is an outside
read. Linux only; :func:`available` says whether it works here.
"""

from __future__ import annotations

import ctypes
import os
import struct

IN_ACCESS = 0x001
IN_OPEN = 0x020
IN_ISDIR = 0x40000000
IN_NONBLOCK = 0o4000
IN_CLOEXEC = 0o2000000
_EVENT = struct.Struct("iIII")

try:
    _libc = ctypes.CDLL(None, use_errno=True)
    _libc.inotify_init1.argtypes = [ctypes.c_int]
    _libc.inotify_add_watch.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_uint32]
except (OSError, AttributeError):
    _libc = None


def available() -> bool:
    return _libc is not None and hasattr(_libc, "inotify_init1")


class OpenWatch:
    """``with OpenWatch(folder) as w: ...`` then ``w.opened()``: names of files opened in it."""

    def __init__(self, folder: os.PathLike | str):
        self.folder = os.fsencode(folder)
        self.fd = -1
        self._names: list[str] = []

    def __enter__(self) -> OpenWatch:
        if not available():
            raise OSError("inotify is not available")
        self.fd = _libc.inotify_init1(IN_NONBLOCK | IN_CLOEXEC)
        if self.fd < 0 or _libc.inotify_add_watch(self.fd, self.folder, IN_OPEN | IN_ACCESS) < 0:
            raise OSError(ctypes.get_errno(), "inotify_add_watch failed")
        return self

    def _drain(self) -> None:
        while True:
            try:
                buf = os.read(self.fd, 65536)
            except BlockingIOError:
                return
            pos = 0
            while pos + _EVENT.size <= len(buf):
                _wd, mask, _cookie, length = _EVENT.unpack_from(buf, pos)
                name = buf[pos + _EVENT.size : pos + _EVENT.size + length].rstrip(b"\0")
                pos += _EVENT.size + length
                if not mask & IN_ISDIR and name:
                    self._names.append(os.fsdecode(name))

    def opened(self) -> list[str]:
        if self.fd >= 0:
            self._drain()
        return sorted(set(self._names))

    def __exit__(self, *exc) -> None:
        self._drain()
        os.close(self.fd)
        self.fd = -1
