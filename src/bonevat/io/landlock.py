"""Linux Landlock through ``ctypes``: confine this process's file access to a set of regular files.

Landlock (Linux 5.13 and later, when the kernel enables the LSM) lets an unprivileged process
drop its own rights: once :func:`restrict_to_files` returns, the calling thread and every thread
or process it starts afterwards can open for reading only the regular files it was given, and
cannot write, create, remove, link, truncate or execute anything, list any directory, bind or
connect TCP sockets (ABI 4 and later), or signal and reach abstract sockets outside itself (ABI 6
and later). The rights are checked by the kernel on the file the path finally names, after
symlinks, so no spelling of a path (``..``, symlinks, bracketed package paths, search paths)
reaches a file it was not given; a FIFO or device node is never one of the given files.

Threads that already run when :func:`restrict_to_files` is called keep their rights: call it while
the process has one thread (:func:`thread_count`).

The constants are those of ``include/uapi/linux/landlock.h``; the system call numbers (444-446)
are the same on every architecture Linux has added them to since 5.13.
"""

from __future__ import annotations

import ctypes
import os
import sys

SYS_CREATE_RULESET, SYS_ADD_RULE, SYS_RESTRICT_SELF = 444, 445, 446
CREATE_RULESET_VERSION = 1
RULE_PATH_BENEATH = 1
PR_SET_NO_NEW_PRIVS = 38

ACCESS_FS_READ_FILE = 1 << 2
ACCESS_FS_READ_DIR = 1 << 3
#: Every filesystem right of each ABI version (index = version - 1).
_FS_BY_ABI = [(1 << 13) - 1, (1 << 14) - 1, (1 << 15) - 1, (1 << 15) - 1, (1 << 16) - 1]
_NET_ALL = 0b11  # LANDLOCK_ACCESS_NET_BIND_TCP | CONNECT_TCP, ABI 4
_SCOPE_ALL = 0b11  # LANDLOCK_SCOPE_ABSTRACT_UNIX_SOCKET | SIGNAL, ABI 6


class LandlockError(OSError):
    """Landlock is missing or refused a step."""


class _RulesetAttr(ctypes.Structure):
    _fields_ = [
        ("handled_access_fs", ctypes.c_uint64),
        ("handled_access_net", ctypes.c_uint64),
        ("scoped", ctypes.c_uint64),
    ]


class _PathBeneathAttr(ctypes.Structure):
    _pack_ = 1
    _fields_ = [("allowed_access", ctypes.c_uint64), ("parent_fd", ctypes.c_int32)]


def _libc():
    libc = ctypes.CDLL(None, use_errno=True)
    libc.syscall.restype = ctypes.c_long
    return libc


def abi_version() -> int:
    """The kernel's Landlock ABI version; 0 where Landlock is unavailable (not Linux, a kernel
    before 5.13, or the LSM not enabled)."""
    if not sys.platform.startswith("linux"):
        return 0
    try:
        libc = _libc()
    except OSError:
        return 0
    got = libc.syscall(SYS_CREATE_RULESET, None, ctypes.c_size_t(0), ctypes.c_uint32(CREATE_RULESET_VERSION))
    return max(int(got), 0)


def thread_count() -> int:
    """Threads of this process (from /proc)."""
    return len(os.listdir("/proc/self/task"))


def _check(result: int, what: str) -> int:
    if result < 0:
        err = ctypes.get_errno()
        raise LandlockError(err, f"Landlock {what}: {os.strerror(err)}")
    return result


def restrict_to_files(files: list[str], beneath: list[str] = (), listable: list[str] = ()) -> int:
    """Confine this thread (and what it starts) to reading ``files`` (regular files) and the
    files below each folder of ``beneath``, and to listing the folders of ``listable`` and the
    folders below them; nothing else is readable, nothing writable. Returns the ABI version used.
    Raises :class:`LandlockError`."""
    abi = abi_version()
    if abi < 1:
        raise LandlockError(0, "Landlock is not available on this kernel")
    libc = _libc()
    attr = _RulesetAttr(_FS_BY_ABI[min(abi, len(_FS_BY_ABI)) - 1], _NET_ALL if abi >= 4 else 0)
    attr.scoped = _SCOPE_ALL if abi >= 6 else 0
    size = 24 if abi >= 6 else 16 if abi >= 4 else 8
    ruleset = _check(
        libc.syscall(SYS_CREATE_RULESET, ctypes.byref(attr), ctypes.c_size_t(size), ctypes.c_uint32(0)),
        "create_ruleset",
    )
    try:
        rights = [(p, ACCESS_FS_READ_FILE) for p in [*files, *beneath]]
        rights += [(p, ACCESS_FS_READ_DIR) for p in listable]  # and the folders below each
        for path, access in rights:
            fd = os.open(path, os.O_PATH | os.O_CLOEXEC)
            try:
                rule = _PathBeneathAttr(access, fd)
                _check(
                    libc.syscall(
                        SYS_ADD_RULE,
                        ctypes.c_int(ruleset),
                        ctypes.c_int(RULE_PATH_BENEATH),
                        ctypes.byref(rule),
                        ctypes.c_uint32(0),
                    ),
                    f"add_rule {path!r}",
                )
            finally:
                os.close(fd)
        _check(libc.prctl(PR_SET_NO_NEW_PRIVS, 1, 0, 0, 0), "no_new_privs")
        _check(libc.syscall(SYS_RESTRICT_SELF, ctypes.c_int(ruleset), ctypes.c_uint32(0)), "restrict_self")
    finally:
        os.close(ruleset)
    return abi
